"""Safety as policy: how every run ends, what stops motion, and who may use a port.

- `ending(joints, on_exit)`: the one shutdown path, a context manager whose ``finally`` leaves
  the arm in the configured state (``hold``: goals set to where the joints are; ``torque_off``)
  on a normal exit, SIGINT, SIGTERM, SIGHUP or any exception, disarms the bus watchdog so a
  holding arm is not faulted later, and reports why the run ended (the log's stop record).
- `StopSignals`: SIGINT, SIGTERM and SIGHUP raise once in the main thread, so they unwind
  through that ``finally`` instead of killing the process mid-write; later ones are ignored.
- `check_in_range`: a joint outside its calibrated range stops motion with a one-line reason.
- `target_breach`: a target point inside an obstacle (closer than the margin) is refused.
- `PortLock` (from `armctl.hal.port`): an exclusive lock per serial port.
"""

from __future__ import annotations

import contextlib
import math
import signal
import sys
from collections.abc import Callable, Iterator, Sequence
from typing import Protocol

import numpy as np

from armctl.errors import ArmctlError, InputError, SafetyStop
from armctl.hal.port import PortLock as PortLock  # the lock lives with the port it guards
from armctl.kinematics.obstacles import Circle, HalfPlane, Obstacle, Segment

ON_EXIT = ("hold", "torque_off")
# A joint may sit this far outside its calibrated range before it counts as having left it:
# servos settle a few ticks past a goal at the limit (0.035 rad ≈ 2° ≈ 23 ticks on an XL430).
RANGE_SLACK = 0.035


class Joints(Protocol):
    """The part of the HAL's joint-level arm the safety policy needs."""

    def read_positions(self) -> np.ndarray: ...
    def write_goals(self, q: np.ndarray) -> np.ndarray: ...
    def disable(self) -> None: ...
    def disarm_watchdog(self) -> None: ...


def describe(exc: BaseException) -> str:
    """An exception as the reason a run ended, for the log's stop record."""
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted (SIGINT)"
    if isinstance(exc, ArmctlError):
        return str(exc)
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


class StopSignals:
    """SIGINT, SIGTERM and SIGHUP as exceptions in the main thread, once.

    The first signal raises where the program is (SIGINT as KeyboardInterrupt, the CLI's exit
    130; SIGTERM and SIGHUP as `SafetyStop`, exit 1), so it unwinds through the same ``finally``
    as any error. Every later one is ignored: a second Ctrl-C while the arm is being settled must
    not cut the settling short or print a traceback. Inside `shield()` (the settling itself) even
    a first signal only marks the run stopped and is raised when the shield lifts. Outside the
    main thread (a UI's worker, say) Python cannot install handlers: a no-op there.
    """

    SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP")
                    if hasattr(signal, name))

    def __init__(self) -> None:
        self.fired: int | None = None
        self._raised = False
        self._shielded = 0
        self._previous: dict[int, Callable[[int, object], object] | int | None] = {}

    def _error(self, signum: int) -> BaseException:
        self._raised = True
        if signum == signal.SIGINT:
            return KeyboardInterrupt()
        return SafetyStop(f"stopped by {signal.Signals(signum).name}")

    def _handler(self, signum: int, frame: object) -> None:
        if self.fired is not None:
            return  # the run is already ending
        self.fired = signum
        if not self._shielded:
            raise self._error(signum)

    @contextlib.contextmanager
    def shield(self) -> Iterator[None]:
        """Signals are held off for the duration; the first is raised afterwards."""
        self._shielded += 1
        try:
            yield
        finally:
            self._shielded -= 1
        if not self._shielded and self.fired is not None and not self._raised:
            raise self._error(self.fired)

    def __enter__(self) -> StopSignals:
        try:
            for signum in self.SIGNALS:
                self._previous[signum] = signal.signal(signum, self._handler)
        except ValueError:  # not the main thread
            self._previous.clear()
        return self

    def __exit__(self, *exc: object) -> None:
        for signum, previous in self._previous.items():
            signal.signal(signum, previous)
        self._previous.clear()


@contextlib.contextmanager
def ending(joints: Joints, on_exit: str, *, report: Callable[[str], None] | None = None,
           signals: StopSignals | None = None,
           on_end: Callable[[str, str], None] | None = None) -> Iterator[StopSignals]:
    """The one shutdown path: run the body; whatever ends it (a normal finish, an exception,
    SIGINT, SIGTERM, SIGHUP, a second Ctrl-C), leave the arm in `on_exit` state with signals held
    off, then call ``on_end(reason, what_was_done)`` (the log's stop record). ``reason`` is
    "done" after a normal finish. ``signals``: an outer `StopSignals` to use (one is made and
    installed for the body otherwise)."""
    if on_exit not in ON_EXIT:
        raise InputError(f"control.on_exit: {on_exit!r} is not one of {', '.join(ON_EXIT)}")
    with contextlib.ExitStack() as stack:
        if signals is None:
            signals = stack.enter_context(StopSignals())
        reason = "done"
        try:
            yield signals
        except BaseException as exc:
            reason = describe(exc)
            raise
        finally:
            with signals.shield():
                done = settle_arm(joints, on_exit, report=report)
                if on_end is not None:
                    on_end(reason, done)


def settle_arm(joints: Joints, on_exit: str, *, report: Callable[[str], None] | None = None
               ) -> str:
    """Put the arm in its exit state now; returns what was done. Never raises an ArmctlError:
    it runs inside ``finally`` and must not hide the error that got us here."""
    done = []
    try:
        if getattr(joints, "watchdog_s", None) is not None:
            joints.disarm_watchdog()
    except (ArmctlError, OSError):
        pass
    try:
        if on_exit == "torque_off":
            joints.disable()
            done.append("torque off")
        else:
            joints.write_goals(joints.read_positions())
            done.append("holding")
    except (ArmctlError, OSError) as exc:
        # The bus (or a servo in alarm) may be why we are stopping. Holding then needs nothing:
        # every servo keeps its last goal, one cycle's step from where it is; torque off would
        # let go of the healthy joints for nothing.
        kept = "; they keep their last goals" if on_exit == "hold" else ""
        done.append(f"could not reach the servos to {on_exit} ({exc}){kept}")
    message = "; ".join(done)
    if report is not None:
        report(message)
    return message


def check_in_range(q: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                   names: Sequence[str], slack: float = RANGE_SLACK) -> None:
    """Raise `SafetyStop` naming the first joint outside its calibrated range."""
    if all(lo - slack <= a <= hi + slack
           for a, lo, hi in zip(q.tolist(), lower.tolist(), upper.tolist(), strict=True)):
        return  # the every-cycle case, in plain floats (NaN fails the comparison)
    out = (q < lower - slack) | (q > upper + slack) | ~np.isfinite(q)
    if np.any(out):
        i = int(np.argmax(out))
        raise SafetyStop(
            f"joint {names[i]!r} at {math.degrees(q[i]):.1f}° left its calibrated range "
            f"[{math.degrees(lower[i]):.1f}°, {math.degrees(upper[i]):.1f}°]; "
            "check for a collision or a slipped horn, then recalibrate"
        )


def point_clearance(point: Sequence[float], obstacle: Obstacle) -> float:
    """Distance from a point to an obstacle's surface (negative inside)."""
    p = np.asarray(point, dtype=float)
    if isinstance(obstacle, Circle):
        return float(np.hypot(*(p - np.asarray(obstacle.center))) - obstacle.radius)
    if isinstance(obstacle, HalfPlane):
        n = np.asarray(obstacle.normal, dtype=float)
        return float(np.dot(p - np.asarray(obstacle.point), n / np.linalg.norm(n)))
    if isinstance(obstacle, Segment):
        a, b = np.asarray(obstacle.start, dtype=float), np.asarray(obstacle.end, dtype=float)
        ab = b - a
        denom = float(np.dot(ab, ab))
        t = 0.0 if denom == 0 else float(np.clip(np.dot(p - a, ab) / denom, 0.0, 1.0))
        return float(np.hypot(*(p - (a + t * ab))) - obstacle.radius)
    raise TypeError(f"unknown obstacle {obstacle!r}")


def target_breach(point: Sequence[float], obstacles: Sequence[Obstacle], margin: float,
                  tip_radius: float = 0.0) -> str | None:
    """Why a target point would breach clearance, or None when it keeps `margin` from all."""
    for k, obstacle in enumerate(obstacles):
        gap = point_clearance(point, obstacle) - tip_radius
        if gap < margin:
            kind = type(obstacle).__name__.lower()
            return (f"target ({point[0]:.3f}, {point[1]:.3f}) is {gap * 1000:.0f} mm from "
                    f"obstacle {k} ({kind}), closer than the {margin * 1000:.0f} mm margin")
    return None


def warn(message: str) -> None:
    print(message, file=sys.stderr, flush=True)
