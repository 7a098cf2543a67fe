"""The `constraint` solve and the control loop's constrained step, on the one IK engine.

Both are `ik.loop.iterate` with a `ConstraintFilter`: the compiled step (`ik.step.propose`)
proposes, the filter's compiled damper rows decide whether the DAQP velocity-damper QP has to
replace the proposal, and its compiled true-distance check shortens what it returns. There is no
second copy of the iteration here: what the names below add is only what each caller keeps
between calls.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from armctl.kinematics.avoidance.constraint import ConstraintFilter
from armctl.kinematics.clearance import Geometry
from armctl.kinematics.ik import step
from armctl.kinematics.ik.loop import Engine, IKRun, damping_floor, filtered_step, iterate
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.targets import Target


def supports(settings: SolverSettings, targets: Sequence[Target] = ()) -> bool:
    """Whether the compiled step runs the constrained solve: every method, any targets
    (positions, orientations, holds)."""
    return step.supports(settings)


def constrained_iterate(geo: Geometry, q0: np.ndarray, targets: Sequence[Target],
                        settings: SolverSettings, holds: Sequence[int] = (),
                        record_path: bool = False) -> IKRun:
    """Iterate under the dampers from q0 until reached, at rest or out of iterations.

    Same statuses as `iterate`: reached; unreachable (at rest short of it: against an
    obstacle, a limit, or stretched out); stalled (out of iterations). `holds` are the indices
    of the targets that are locked tips (equality rows of the QP)."""
    return iterate(geo.arm, q0, targets, settings, ConstraintFilter(geo, settings, holds),
                   record_path=record_path)


class ConstrainedStep:
    """One iteration of `constrained_iterate` (no holds) as a reusable callable: the control
    loop's IK step, with its filter (and the filter's buffers) and its engine kept for the
    controller's life; a new goal every cycle is written into the engine's packed targets
    (`Engine.retarget`), not a new engine. Returns the same q as
    ``constrained_iterate(geo, q0, targets, settings).q`` with ``settings.max_iterations == 1``:
    the same start (`Engine.start`), the same first iteration (`ik.loop.filtered_step`), only
    without the loop's bookkeeping (status, path, the pose settled at the result)."""

    def __init__(self, geo: Geometry, settings: SolverSettings) -> None:
        self.geo = geo
        self.settings = settings
        self.filt = ConstraintFilter(geo, settings)
        self._engine: Engine | None = None  # the compiled step's packed targets and scratch

    def __call__(self, q0: np.ndarray, targets: Sequence[Target]) -> np.ndarray:
        arm, settings, targets = self.geo.arm, self.settings, tuple(targets)
        eng = self._engine
        if eng is None or not eng.retarget(targets):  # (a hold is never retargeted)
            if not step.supports(settings) or any(t.position is None for t in targets):
                return iterate(arm, q0, targets, settings, self.filt).q
            eng = self._engine = Engine(arm, targets, settings, filtered=True)
        eng.start(q0)
        q = eng.q.copy()
        if eng.worst <= settings.tolerance or settings.max_iterations < 1:
            return q
        return filtered_step(eng, q, damping_floor(settings, eng.worst), arm, targets,
                             settings, self.filt)
