"""One controlled session on an arm: lock the port, connect, enable, run, always end safely.

Every command that moves servos (`move`, `home`, `teleop`, `demo`, `bench control`) goes through
`session`, so the policy is in one place: a second instance on the same port is refused (the
HAL's `open_locked`), SIGINT, SIGTERM and SIGHUP unwind like any error (a second Ctrl-C is
ignored), and whatever happens the planner's worker stops, the arm ends in ``control.on_exit``
state, the log ends with a ``stop`` record naming the reason ("done" after a normal finish) and
the port and its lock are released.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import cast

from armctl.clock import Clock, SteppedClock
from armctl.config import ArmConfig
from armctl.control.limits import MotionLimits
from armctl.control.log import CycleLog
from armctl.control.loop import Controller
from armctl.control.safety import StopSignals, ending, warn


class PacedClock:
    """Wall-clock time for a simulated arm, so a person can watch it (teleop on ``--port sim``).

    ``now()`` is the wall clock (shifted to start where the simulated clock was), and ``sleep``
    advances the simulated servos to the wall-clock time it waits until. The controller's
    deadlines, rate and overruns are then real ones, as on hardware, and the servos move by the
    time that really passed, however late a cycle runs.
    """

    simulated = False

    def __init__(self, inner: SteppedClock) -> None:
        self.inner = inner
        self._offset = inner.now() - time.monotonic()

    def resync(self) -> None:
        """Start again from the simulated clock's present: wall time spent before the run (a
        compile) is not time the servos saw without a goal."""
        self._offset = self.inner.now() - time.monotonic()

    def now(self) -> float:
        return time.monotonic() + self._offset

    def sleep(self, dt: float) -> None:
        until = self.now() + max(dt, 0.0)
        self.inner.advance_to(until)
        rest = until - self.now()
        if rest > 0:
            time.sleep(rest)


@contextlib.contextmanager
def session(
    config: ArmConfig,
    port: str | None = None,
    *,
    log_path: str | Path | None = None,
    realtime: bool = False,
    quiet: bool = True,
    sim_positions: Sequence[int] | None = None,
    report: Callable[[str], None] = warn,
    switchable: bool = False,
) -> Iterator[Controller]:
    """A running controller on the arm of `config` (torque on); see the module docstring.

    ``realtime`` paces a simulated arm to the wall clock (hardware always runs on it).
    ``log_path`` overrides ``control.log``. ``report`` gets the one line saying how the arm was
    left (unless ``quiet``). ``switchable`` (teleop, the UI: the user may switch the IK method)
    warms every method's kernels up before the first cycle.
    """
    from armctl.hal.arm import connect

    config = config.with_port(port)
    control = config.control
    log_file = log_path if log_path is not None else control.log
    with StopSignals() as signals, contextlib.ExitStack() as stack:
        joints = connect(config, quiet=quiet, sim_positions=sim_positions)  # takes the lock
        stack.callback(joints.close, control.on_exit)
        log = stack.enter_context(CycleLog(log_file)) if log_file else None
        clock: Clock = joints.clock
        if realtime and clock.simulated:  # the simulator's clock: a SteppedClock
            clock = PacedClock(cast(SteppedClock, clock))
        controller = Controller(
            joints, config.arm, config.obstacles, control.solver_settings(),
            MotionLimits.of(config.arm.n, control.max_speed, control.max_accel,
                            control.max_jerk),
            control.rate_hz, clock=clock, log=log, priority=control.realtime_priority,
            switchable=switchable,
        )

        def end(reason: str, done: str) -> None:
            controller.log_event("stop", reason=reason, on_exit=control.on_exit, done=done)

        # Exits run last-in first-out: the planner's worker stops, the arm is settled and the
        # stop record written (signals held off), then the log closes, then the port and its
        # lock are released.
        stack.enter_context(ending(joints, control.on_exit, signals=signals, on_end=end,
                                   report=None if quiet else report))
        stack.callback(controller.close)
        if isinstance(clock, PacedClock):
            controller.warm_up()
            clock.resync()
        controller.enable_torque()
        yield controller
