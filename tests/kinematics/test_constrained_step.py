"""The control loop's IK step (`ConstrainedStep`) is one iteration of `constrained_iterate`.

It keeps its filter, its engine and their buffers between calls and stops after the step; the
q it returns must be the one `constrained_iterate(..., max_iterations=1).q` returns, QP path
included, whatever the buffers held before.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from armctl.config import default_config
from armctl.kinematics.avoidance.fast import ConstrainedStep, constrained_iterate
from armctl.kinematics.clearance import geometry
from armctl.kinematics.ik.loop import Engine, StepContext, iterate
from armctl.kinematics.model import Arm
from armctl.kinematics.obstacles import Circle, HalfPlane
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.targets import Target


def test_one_step_is_one_iteration_of_the_compiled_loop() -> None:
    config = default_config()
    obstacles = (*config.obstacles, HalfPlane((0.0, -0.23), (0.0, 1.0)))
    arm = config.arm
    geo = geometry(arm, obstacles)
    settings = replace(config.control.solver_settings(), avoidance="constraint",
                       max_iterations=1)
    step = ConstrainedStep(geo, settings)
    rng = np.random.default_rng(0)
    same_targets = (Target(arm.n - 1, (0.12, 0.1)),)
    for k in range(400):
        q = rng.uniform(arm.lower, arm.upper)
        a, r = rng.uniform(0, 2 * math.pi), rng.uniform(0.05, 0.3)
        targets = same_targets if k % 3 == 0 else (Target(arm.n - 1, (r * math.cos(a),
                                                                      r * math.sin(a))),)
        assert np.array_equal(step(q, targets), constrained_iterate(geo, q, targets, settings).q)
    assert step.filt.qp_solves > 50  # the damper-bound (QP) path was taken too


def test_a_retargeted_engine_solves_like_a_new_one() -> None:
    # the control loop's goal moves every cycle: the engine repacks it in place, and only
    # when the targets keep their links, orientation rows and holds
    arm = default_config().arm
    settings = SolverSettings(max_iterations=30)
    first = (Target(arm.n - 1, (0.12, 0.1)),)
    eng = Engine(arm, first, settings, filtered=True)
    rng = np.random.default_rng(1)
    for _ in range(20):
        q0 = rng.uniform(arm.lower, arm.upper)
        a, r = rng.uniform(0, 2 * math.pi), rng.uniform(0.05, 0.3)
        targets = (Target(arm.n - 1, (r * math.cos(a), r * math.sin(a))),)
        assert eng.retarget(targets)
        kept = iterate(arm, q0, targets, settings, step_filter=_identity, engine=eng)
        new = iterate(arm, q0, targets, settings, step_filter=_identity)
        assert np.array_equal(kept.q, new.q) and kept.iterations == new.iterations
    assert not eng.retarget((Target(arm.n - 2, (0.1, 0.1)),))
    assert not eng.retarget((Target(arm.n - 1, (0.1, 0.1), orientation=0.2),))
    assert not eng.retarget((*first, Target(0, (0.05, 0.0))))
    assert eng.targets == targets  # a refused retarget changes nothing


def _identity(ctx: StepContext) -> np.ndarray:
    return ctx.dq_task


def test_a_filter_that_must_grow_its_damper_rows_steps_as_one_with_room() -> None:
    # an 8-link arm among four circles often has over a dozen rows that can bind; a filter
    # with room for one row must grow its buffers mid-call and give the same steps
    config = default_config()
    arm = Arm.serial([0.04] * 8, [(-2.6, 2.6)] * 8)
    obstacles = (Circle((0.15, 0.1), 0.03), Circle((-0.1, 0.15), 0.03),
                 Circle((0.05, -0.2), 0.04), Circle((-0.2, -0.05), 0.03))
    geo = geometry(arm, obstacles)
    settings = replace(config.control.solver_settings(), avoidance="constraint",
                       max_iterations=1)
    roomy, tight = ConstrainedStep(geo, settings), ConstrainedStep(geo, settings)
    tight.filt._grow(1)
    rng = np.random.default_rng(2)
    for _ in range(100):
        q = rng.uniform(arm.lower, arm.upper)
        targets = (Target(arm.n - 1, tuple(rng.uniform(-0.25, 0.25, 2))),)
        assert np.array_equal(roomy(q, targets), tight(q, targets))
    assert tight.filt._rows.shape[0] > 1 and tight.filt.qp_solves > 20
