"""Obstacle avoidance: step filters for the IK loop, and the local solve under them.

`make_step_filter` picks the mode from `settings.avoidance`:
- ``constraint`` (default): velocity dampers as hard QP constraints; the clearance never drops
  below the margin on any iterate (`constraint.ConstraintFilter`).
- ``nullspace``: Maciejewski & Klein 1985, escape velocities in the task's null space
  (`nullspace.NullspaceFilter`); the course's method, with no guarantee.
- ``none``: no filter.

What to do when the local solve gets stuck (the planner, the best safe pose) is the policy's,
in `armctl.kinematics.solve`; this package imports nothing above it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from armctl.kinematics.avoidance import fast
from armctl.kinematics.avoidance.constraint import ConstraintFilter
from armctl.kinematics.avoidance.nullspace import NullspaceFilter
from armctl.kinematics.clearance import Geometry, geometry
from armctl.kinematics.free import distance_bound
from armctl.kinematics.ik.loop import IKRun, StepFilter, iterate
from armctl.kinematics.model import Arm
from armctl.kinematics.obstacles import Obstacle
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.targets import Target

__all__ = ["ConstraintFilter", "NullspaceFilter", "filter_for", "local_solve",
           "make_step_filter"]


def filter_for(geo: Geometry, settings: SolverSettings,
               holds: Sequence[int] = ()) -> StepFilter | None:
    """The step filter of `settings.avoidance` for a packed scene."""
    if settings.avoidance == "none" or not geo.pairs:
        return None
    if settings.avoidance == "nullspace":
        return NullspaceFilter(geo, settings)
    return ConstraintFilter(geo, settings, holds)


def local_solve(geo: Geometry, q0: np.ndarray, targets: Sequence[Target],
                settings: SolverSettings, holds: Sequence[int] = (),
                record_path: bool = False) -> IKRun:
    """The local solve under `settings.avoidance`: the compiled constraint loop
    (`fast.constrained_iterate`) for dls with position targets within reach, else the reference
    loop with the mode's step filter (its Levenberg–Marquardt λ stretches an arm toward a target
    out of reach far faster than the compiled loop's fixed schedule)."""
    if (settings.avoidance == "constraint" and geo.pairs and fast.supports(settings, targets)
            and all(distance_bound(geo.arm, t) <= settings.tolerance for t in targets)):
        return fast.constrained_iterate(geo, q0, targets, settings, holds, record_path)
    return iterate(geo.arm, q0, targets, settings, step_filter=filter_for(geo, settings, holds),
                   record_path=record_path)


def make_step_filter(arm: Arm, obstacles: Sequence[Obstacle], settings: SolverSettings,
                     holds: Sequence[int] = ()) -> StepFilter | None:
    """The step filter for `ik_step`/`iterate`, or None (mode `none`, or nothing to avoid).

    `holds` are indices of targets that are locked tips: `constraint` keeps them as equality
    rows so they do not drift. Cheap to call every control cycle (the scene is cached)."""
    return filter_for(geometry(arm, tuple(obstacles)), settings, holds)
