"""Solver settings shared by IK, obstacle avoidance and the control loop (docs/reference.md).

One frozen dataclass so a problem file, the controller and the benchmark all pass the same thing.
Lengths are metres, angles radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

from armctl.errors import InputError

METHODS: tuple[str, ...] = ("transpose", "pinv", "dls", "sdls")
AVOIDANCE_MODES: tuple[str, ...] = ("constraint", "nullspace", "none")


@dataclass(frozen=True)
class SolverSettings:
    """How the iterative solver runs.

    damping    λ of damped least squares, in metres (Buss 2004, eq. 11). 0.05 m is a quarter of a
               desk-sized arm's reach: enough to keep steps small near singularities while the
               target error is still large. `iterate` adapts it Levenberg–Marquardt style from
               there, down to a floor that shrinks with the error (`ik.loop.next_damping`,
               `ik.loop.damping_floor`); `ik_step` uses it as given.
    tolerance  a position target is reached when its tip is within this distance (m).
    orientation_tolerance  an orientation target is reached when its angle error is below this
               (rad). 1e-3 rad is below one tick of a 4096-tick Dynamixel (1.53 mrad).
    max_step   the largest joint step per iteration (rad, max-norm); bigger steps scale down
               uniformly, so the direction is kept. For dls it scales with the trust radius
               (`max_error`): max_step · radius / max_error, so it holds as given whenever the
               radius does not grow (obstacles, holds, one step of the control loop).
    max_error  Buss's D_max: the task error each iteration aims at is clamped to this length (m),
               so the linearisation is trusted only nearby (Buss & Kim 2005, sec. 4, ClampMag).
               For dls it is the trust radius's start and floor: without obstacles or holds
               the radius grows after a clamped step the linear model predicted well
               (`ik.loop.next_radius`), so a far target takes a few long steps.
    alpha      a fixed step size for `transpose`; None uses Buss's α = ⟨e, JJᵀe⟩/⟨JJᵀe, JJᵀe⟩
               (Buss 2004, eq. 7).
    gamma_max  SDLS's largest joint change per singular vector (Buss & Kim 2005: π/4).
    margin     the clearance obstacle avoidance keeps from every obstacle (m).
    avoidance  how obstacles are avoided: "constraint" (hard constraints), "nullspace"
               (Maciejewski & Klein 1985), "none".
    plan_nodes the planner's budget when local avoidance gets stuck: how many tree nodes
               (RRT samples and constrained steps) it may add in all. A count of work, not
               seconds, so the answer is the same on any machine, loaded or not, cold or warm.
    rest_step  the arm is at rest when the last joint step is below this (rad, max-norm).
    damper_gain  ξ of the velocity dampers (Faverjon & Tournassoud 1987): one iteration may close
               at most this fraction of a pair's gap above `margin` (0 < ξ <= 1).
    seed       the planner's random seed: the same problem always gets the same path.
    """

    method: str = "dls"
    damping: float = 0.05
    tolerance: float = 1e-4
    max_iterations: int = 300
    margin: float = 0.01
    avoidance: str = "constraint"
    plan_nodes: int = 16000
    max_step: float = 0.5
    max_error: float = 0.05
    alpha: float | None = None
    gamma_max: float = math.pi / 4
    rest_step: float = 1e-6
    damper_gain: float = 0.5
    seed: int = 0
    orientation_tolerance: float = 1e-3

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise InputError(f"solver.method: {self.method!r} is not one of {', '.join(METHODS)}")
        if self.avoidance not in AVOIDANCE_MODES:
            raise InputError(
                f"solver.avoidance: {self.avoidance!r} is not one of {', '.join(AVOIDANCE_MODES)}"
            )
        for name in ("max_iterations", "plan_nodes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError(f"solver.{name}: must be a whole number >= 1")
        for name in ("damping", "margin"):
            _finite(name, getattr(self, name), strict=False)
        for name in ("tolerance", "orientation_tolerance", "max_step", "max_error", "gamma_max",
                     "rest_step"):
            _finite(name, getattr(self, name), strict=True)
        if not (isinstance(self.damper_gain, (int, float)) and 0 < self.damper_gain <= 1):
            raise InputError(f"solver.damper_gain: must be in (0, 1], got {self.damper_gain!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise InputError(f"solver.seed: must be a whole number, got {self.seed!r}")
        if self.alpha is not None:
            _finite("alpha", self.alpha, strict=True)

    @classmethod
    def keys(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    @property
    def solve_tolerance(self) -> float:
        """The one tolerance the iteration stops at (it has one for every row): the tighter of
        the two, so each kind of target then meets its own."""
        return min(self.tolerance, self.orientation_tolerance)


RETIRED: dict[str, str] = {
    "plan_time": "no longer read: the planner's budget counts work, not seconds, so an answer "
                 "cannot depend on the machine's speed or load; use plan_nodes (default 16000) "
                 "instead",
}
"""Keys problem files used to have, and what to write instead."""


def _finite(name: str, value: Any, *, strict: bool) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"solver.{name}: must be a finite number, got {value!r}")
    if value < 0 or (strict and value == 0):
        raise InputError(f"solver.{name}: must be {'>' if strict else '>='} 0, got {value!r}")
