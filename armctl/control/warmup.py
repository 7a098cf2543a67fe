"""JIT warm-up: compile the cycle's kernels before the first cycle, the planner's in its worker.

Why: numba compiles a kernel on its first call (or loads it from its on-disk cache); a 6 ms first
cycle is an overrun, and compiling the planner takes seconds of CPU. Nothing here moves the arm
or changes a result: the solver is pure and the warm-up plan's answer is thrown away.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from armctl.kinematics.model import Arm
from armctl.kinematics.obstacles import Circle, Obstacle
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.targets import Target

if TYPE_CHECKING:
    from armctl.kinematics.solve import Problem

Solver = Callable[[np.ndarray, Sequence[Target]], np.ndarray]
Clearance = Callable[[np.ndarray], float]


def warm_cycle(arm: Arm, q: np.ndarray, solver: Solver, clearance: Clearance | None) -> None:
    """Run the solver on a few targets around the arm, and the clearance once, at `q`."""
    bx, by = arm.base
    r = 0.6 * arm.link_reach[-1]
    for k in range(4):
        a = k * math.pi / 2 + 0.3
        solver(q, [Target(arm.n - 1, (bx + r * math.cos(a), by + r * math.sin(a)))])
    if clearance is not None:
        clearance(q)


def planner_warmup(arm: Arm, obstacles: Sequence[Obstacle], settings: SolverSettings,
                   q: np.ndarray) -> Problem | None:
    """A problem that makes the planner run (a target just behind the first post), or None when
    there is nothing a planner would be asked about."""
    from armctl.kinematics.solve import Problem

    circles = [ob for ob in obstacles if isinstance(ob, Circle)]
    if not circles or settings.avoidance == "none":
        return None
    ob = circles[0]
    bx, by = arm.base
    d = math.hypot(ob.center[0] - bx, ob.center[1] - by) or 1.0
    gap = ob.radius + settings.margin + 0.02
    behind = (ob.center[0] + (ob.center[0] - bx) / d * gap,
              ob.center[1] + (ob.center[1] - by) / d * gap)
    return Problem(arm, tuple(float(a) for a in q), (Target(arm.n - 1, behind),), settings,
                   tuple(obstacles), "warm-up")
