"""The compiled constraint loop keeps the same promises as the reference loop with the filter."""

from __future__ import annotations

import numpy as np
import pytest

from armctl.bench import scenes
from armctl.kinematics.avoidance import make_step_filter
from armctl.kinematics.avoidance.fast import constrained_iterate, supports
from armctl.kinematics.clearance import clearance_at, geometry
from armctl.kinematics.fk import forward
from armctl.kinematics.ik.loop import iterate
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.targets import Target, resolve_holds

S = SolverSettings(margin=scenes.MARGIN)


@pytest.mark.parametrize("cls", ["squeeze", "trap", "tree"])
def test_every_iterate_keeps_the_margin_and_ends_like_the_reference(cls):
    for sc in scenes.generate(cls, 6, seed=11):
        geo = geometry(sc.arm, sc.obstacles)
        targets = resolve_holds(sc.arm, np.asarray(sc.start), sc.targets)
        holds = [k for k, t in enumerate(sc.targets) if t.position is None]
        fast = constrained_iterate(geo, np.asarray(sc.start), targets, S, holds, True)
        assert min(clearance_at(geo, q) for q in fast.path) >= S.margin - 1e-9
        ref = iterate(sc.arm, np.asarray(sc.start), targets, S,
                      step_filter=make_step_filter(sc.arm, sc.obstacles, S, holds))
        assert (fast.status == "reached") == (ref.status == "reached") or \
            abs(fast.error - ref.error) < 5e-3
        if holds:
            home = forward(sc.arm, np.asarray(sc.start)).tips[targets[holds[0]].link]
            drift = max(np.linalg.norm(forward(sc.arm, q).tips[targets[holds[0]].link] - home)
                        for q in fast.path)
            assert drift <= 1e-3


@pytest.mark.parametrize("method", ["dls", "transpose", "pinv", "sdls"])
def test_every_method_takes_the_compiled_step_with_any_targets(method):
    s = SolverSettings(method=method, margin=scenes.MARGIN)
    assert supports(s, (Target(2, (0.1, 0.1)),))
    assert supports(s, (Target(2, (0.1, 0.1), orientation=0.3),))
