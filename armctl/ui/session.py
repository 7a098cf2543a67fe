"""The UI's one adapter to `armctl.control`: the live arm as the browser drives it.

Everything the page does to the real (or simulated) arm goes through `LiveArm`, on top of the
controller's public surface (`set_targets`, `hold`, `resume`, `cycle`, `stats`, `q_cmd`, `last`,
`joint_path`) and of teleop's key handling (`Teleop.press`: the page's keys are the curses
teleop's keys, with the same workspace clamp, home planning and torque hand-over). The session
itself (port lock, exit policy, pacing to the wall clock) is `armctl.control.session.session`,
exactly as `teleop` uses it. Keep controller-specific code in this module only.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from armctl.config import ArmConfig
from armctl.control.loop import Controller, Cycle, with_method
from armctl.control.teleop import Teleop, clamp_to_workspace, servo_line
from armctl.errors import SafetyStop
from armctl.kinematics.fk import forward
from armctl.kinematics.targets import Target
from armctl.ui.teach import arm_json, obstacles_json, pose_json


@contextlib.contextmanager
def live_session(config: ArmConfig, port: str | None = None, *,
                 log_path: str | Path | None = None) -> Iterator[LiveArm]:
    """A `LiveArm` on a running controller, paced to the wall clock (a person watches it);
    on leaving, the arm is in ``control.on_exit`` state, whatever happened."""
    from armctl.control.session import session

    with session(config, port, log_path=log_path, realtime=True, switchable=True) as ctl:
        yield LiveArm(ctl, config)


def _xy(p: Any) -> list[float]:
    return [round(float(p[0]), 6), round(float(p[1]), 6)]


class LiveArm:
    """The controller as the page sees it: drags, locks, keys, buttons in; a snapshot out.

    Not thread-safe: one thread (the control loop's) calls everything.
    """

    def __init__(self, controller: Controller, config: ArmConfig) -> None:
        self.c = controller
        self.config = config
        self.arm = controller.arm
        status = getattr(controller.joints, "status", None)
        self.teleop = Teleop(controller, config.home(), status=status,
                             tolerance=config.control.tolerance)
        self.locks: dict[int, tuple[float, float]] = {}  # locked link -> where its tip stays

    # --- input ---------------------------------------------------------------------------------

    def key(self, name: str) -> None:
        """A teleop key (`armctl.control.teleop.KEYS`); `q` is the page's Stop, not handled here.
        Keys move the tip target (teleop sets it alone), so the locks are added back."""
        self.teleop.press(name)
        self._lock_targets()

    def drag(self, link: int, x: float, y: float) -> None:
        """Move link `link`'s tip target to (x, y) m; locked joints hold where they are."""
        if not (0 <= link < self.arm.n) or not (math.isfinite(x) and math.isfinite(y)):
            return
        t = self.teleop
        if link == self.arm.n - 1:
            point, clamped = clamp_to_workspace(self.arm, (x, y))
            msg = (f"target clamped to the workspace at ({point[0]:+.3f}, {point[1]:+.3f})"
                   if clamped else "")
            t.state = replace(t.state, target=point, held=False, message=msg)
        else:
            point = (x, y)
            t.state = replace(t.state, held=False, message=f"dragging {self.arm.names[link]}")
        targets = [Target(link, point)] + self._holds(exclude=link)
        try:
            self.c.set_targets(targets)
        except SafetyStop as exc:
            self.c.set_targets(self._holds())
            t.state = replace(t.state, message=str(exc))
            return
        if t.state.torque:
            self.c.resume()

    def _holds(self, exclude: int = -1) -> list[Target]:
        """The locked tips as position targets where they were locked: a hold resolved anew at
        every drag message would creep with the command, a little each time."""
        return [Target(i, p, hold=True) for i, p in sorted(self.locks.items()) if i != exclude]

    def toggle_lock(self, link: int) -> None:
        if not 0 <= link < self.arm.n:
            return
        if link in self.locks:
            del self.locks[link]
            verb = "unlocked"
        else:
            tip = self.command_tip(link)
            self.locks[link] = (float(tip[0]), float(tip[1]))
            verb = "locked"
        self.teleop.state = replace(self.teleop.state,
                                    message=f"{self.arm.names[link]} {verb}")
        self._lock_targets()

    def _lock_targets(self) -> None:
        """The current targets with the locks as they are now (teleop sets only the tip; an
        unlocked joint's hold goes)."""
        current = [t for t in self.c.targets if not t.held and t.link not in self.locks]
        held = self._holds()
        if current + held == list(self.c.targets):
            return
        with contextlib.suppress(SafetyStop):
            holding = self.c.holding
            self.c.set_targets(current + held)
            if holding:
                self.c.hold()

    def hold(self) -> None:
        if not self.teleop.state.held:
            self.teleop.press(" ")

    def resume(self) -> None:
        if self.teleop.state.held and self.teleop.state.torque:
            self.teleop.press(" ")

    def home(self) -> None:
        """Teleop's home (planned); every joint moves, so the locks are let go."""
        self.locks = {}
        self.teleop.press("h")

    def torque(self, on: bool) -> None:
        if self.teleop.state.torque != on:
            self.teleop.press("t")

    def settings(self, method: str | None = None, avoidance: str | None = None,
                 damping: float | None = None) -> None:
        s = with_method(self.c.settings, method=method, avoidance=avoidance)
        if damping is not None and math.isfinite(damping) and damping >= 0:
            s = replace(s, damping=float(damping))
        self.c.set_settings(s)

    # --- the loop --------------------------------------------------------------------------------

    def tick(self) -> Cycle:
        """One controller cycle (it waits for the next tick of the rate)."""
        return self.teleop.tick()

    @property
    def period(self) -> float:
        return self.c.period

    @property
    def sim_chain(self) -> Any:
        """The simulated servos behind an in-process `--port sim` (None otherwise): what the
        arm really did, for tests and benchmarks."""
        return getattr(getattr(self.c.joints, "port", None), "chain", None)

    def command_tip(self, link: int | None = None) -> np.ndarray:
        """Where the commanded pose puts link `link`'s tip (default the last)."""
        q = self.c.q_cmd if self.c.q_cmd is not None else np.zeros(self.arm.n)
        return forward(self.arm, q).tips[self.arm.n - 1 if link is None else link]

    def snapshot(self, with_stats: bool = True) -> dict[str, Any]:
        """Everything the page draws of the live arm, JSON-ready, metres and radians; the
        loop's statistics (a median over every cycle so far) only `with_stats`."""
        c, t = self.c, self.teleop
        cyc = c.last
        q_cmd = c.q_cmd if c.q_cmd is not None else np.zeros(self.arm.n)
        present = cyc.present if cyc is not None else q_cmd
        path = [_xy(forward(self.arm, q).tips[-1]) for q in c.joint_path]
        targets = [{"link": tg.link, "position": None if tg.position is None
                    else _xy(tg.position)} for tg in c.targets]
        clearance = cyc.present_clearance if cyc is not None else math.inf
        out = {
            "present": [float(a) for a in present],
            "command": [float(a) for a in q_cmd],
            "present_pose": pose_json(self.arm, present),
            "command_pose": pose_json(self.arm, q_cmd),
            "targets": targets,
            "tip_target": _xy(t.state.target),
            "locks": sorted(self.locks),  # link indices
            "path": path,
            "error": float(cyc.error) if cyc is not None else None,
            "clearance": float(clearance) if math.isfinite(clearance) else None,
            "method": c.settings.method,
            "avoidance": c.settings.avoidance,
            "damping": c.settings.damping,
            "step_mm": t.state.step * 1000,
            "held": t.state.held,
            "torque": t.state.torque,
            "message": t.state.message,
            "servos": [servo_line(s) for s in t.servos],
            "servo_errors": any(bool(s.hardware_errors) for s in t.servos),
        }
        if with_stats:
            stats = c.stats()
            out.update(rate_hz=round(stats.rate_hz, 2), overruns=stats.overruns,
                       bus_bound=stats.bus_bound, stalled=stats.stalled,
                       worst_ms=round(stats.worst_cycle_s * 1e3, 3), cycles=stats.cycles)
        return out


def arm_description(config: ArmConfig, margin: float) -> dict[str, Any]:
    """The static part of the live view: links, limits, obstacles, margin, reach."""
    return {"arm": arm_json(config.arm), "obstacles": obstacles_json(config.obstacles),
            "margin": margin, "name": config.name, "on_exit": config.control.on_exit}
