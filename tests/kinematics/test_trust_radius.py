"""dls's trust radius: Buss & Kim's D_max (and max_step) as where it starts, grown after steps
the linear model predicted well, so a far target takes a few long steps; kept as set where a
first-order model is trusted only nearby (a step filter, a hold)."""

from __future__ import annotations

import math

import numpy as np

from armctl.kinematics.fk import forward
from armctl.kinematics.ik.loop import StepContext, iterate
from armctl.kinematics.model import Arm, Link
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.targets import Target

ARM = Arm.serial([0.1, 0.1, 0.1], [(-math.inf, math.inf), (-2.6, 2.6), (-2.6, 2.6)])
START = np.array([0.3, 0.4, 0.3])
FAR = [(Target(2, xy),) for xy in ((-0.2, 0.1), (0.0, -0.25), (-0.25, 0.0), (0.1, -0.2))]
# 0.4-0.5 m from the start's tip (0.23, 0.18): across the workspace


def _identity(ctx: StepContext) -> np.ndarray:
    return ctx.dq_task  # a filter that changes nothing: the steps of a loop without growth


def test_far_targets_take_a_third_fewer_iterations_than_with_the_bounds_as_set():
    settings = SolverSettings()
    grown = [iterate(ARM, START, t, settings, record_path=True) for t in FAR]
    kept = [iterate(ARM, START, t, settings, step_filter=_identity, record_path=True)
            for t in FAR]
    assert all(r.status == "reached" for r in grown + kept)
    assert sum(r.iterations for r in grown) <= 0.7 * sum(r.iterations for r in kept)
    steps = [np.abs(np.diff(r.path, axis=0)).max() for r in grown]
    assert max(steps) > settings.max_step  # the joint bound grew with the radius
    kept_steps = [np.abs(np.diff(r.path, axis=0)).max() for r in kept]
    assert max(kept_steps) <= settings.max_step + 1e-12  # as set, where nothing grows
    oracle = [iterate(ARM, START, t, settings, compiled=False) for t in FAR]
    assert [r.iterations for r in oracle] == [r.iterations for r in grown]


def test_a_hold_keeps_every_step_within_max_step():
    arm = Arm((Link("torso", 0.08, -1), Link("l1", 0.08, 0), Link("l2", 0.06, 1),
               Link("r1", 0.08, 0), Link("r2", 0.06, 3)))  # two branches off the torso
    settings = SolverSettings()
    q0 = np.array([1.2, 0.6, 0.5, -0.6, -0.5])
    targets = (Target(2), Target(4, (0.2, -0.1)))  # the left hand held, the right dragged
    run = iterate(arm, q0, targets, settings, record_path=True)
    steps = np.abs(np.diff(run.path, axis=0)).max(axis=1)
    assert steps.max() <= settings.max_step + 1e-12
    assert steps.size > 3
    held = forward(arm, q0).tips[2]
    assert np.linalg.norm(forward(arm, run.q).tips[2] - held) <= settings.tolerance
