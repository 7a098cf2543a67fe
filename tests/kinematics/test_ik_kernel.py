"""The compiled step and its numpy oracle give the same iterates, with and without obstacles."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest

from armctl.kinematics.avoidance.constraint import ConstraintFilter
from armctl.kinematics.clearance import clearance_at, geometry
from armctl.kinematics.fk import forward
from armctl.kinematics.ik.loop import iterate
from armctl.kinematics.model import Arm, Link
from armctl.kinematics.obstacles import Circle
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.solve import solve_free
from armctl.kinematics.targets import Target


def random_problems(seed: int, count: int) -> Iterator[tuple[Arm, np.ndarray, list[Target]]]:
    rng = np.random.default_rng(seed)
    for _ in range(count):
        n = int(rng.integers(2, 9))
        links = []
        for i in range(n):
            parent = int(rng.integers(-1, i)) if rng.random() < 0.3 else i - 1
            lim = (-math.inf, math.inf) if rng.random() < 0.5 else (-2.0, 2.0)
            links.append(Link(f"l{i}", float(rng.uniform(0.03, 0.15)), parent, *lim))
        arm = Arm(tuple(links))
        q0 = rng.uniform(-1.0, 1.0, n)
        goal = forward(arm, rng.uniform(-2.0, 2.0, n))
        far = rng.random() < 0.3  # some targets out of reach
        scale = 1.5 if far else 1.0
        targets = [Target(n - 1, tuple(goal.tips[-1] * scale))]
        if rng.random() < 0.3:
            targets.append(Target(0))  # hold the first tip
        if rng.random() < 0.3:
            targets[0] = Target(n - 1, targets[0].position, float(goal.angles[-1]))
        yield arm, q0, targets


@pytest.mark.parametrize("method", ["dls", "pinv", "sdls"])
def test_kernel_matches_numpy_loop_iterate_for_iterate_on_random_trees(method: str) -> None:
    s = SolverSettings(method=method, max_iterations=150)
    statuses = set()
    held = 0
    for arm, q0, targets in random_problems(seed=7, count=40):
        held += any(t.position is None for t in targets)
        fast = iterate(arm, q0, targets, s, record_path=True)
        ref = iterate(arm, q0, targets, s, record_path=True, compiled=False)
        assert fast.status == ref.status
        assert fast.iterations == ref.iterations
        np.testing.assert_allclose(fast.q, ref.q, atol=1e-9)
        np.testing.assert_allclose(fast.path, ref.path, atol=1e-9)
        assert fast.error == pytest.approx(ref.error, abs=1e-12)
        statuses.add(fast.status)
    assert {"reached", "unreachable"} <= statuses  # both outcomes were compared
    assert held >= 5  # and problems with a held tip (the holds' task-priority path)


def test_transpose_kernel_agrees_with_numpy_loop_up_to_rounding_at_rest() -> None:
    # transpose crawls near rest, where accept/reject of steps ~1e-6 rad can flip on the last
    # bit of a sum; the outcome, the tip and the error left must still agree
    s = SolverSettings(method="transpose", max_iterations=150)
    for arm, q0, targets in random_problems(seed=7, count=40):
        fast = solve_free(arm, q0, targets, s, compiled=True)
        ref = solve_free(arm, q0, targets, s, compiled=False)
        assert fast.status == ref.status
        tips = forward(arm, fast.q).tips[-1], forward(arm, ref.q).tips[-1]
        np.testing.assert_allclose(tips[0], tips[1], atol=1e-5)
        assert fast.error == pytest.approx(ref.error, abs=1e-6)



@pytest.mark.parametrize("method", ["dls", "sdls"])
def test_the_compiled_step_under_the_constraint_filter_matches_the_oracle_step_for_step(
        method: str) -> None:
    # random trees with holds, orientations and limits among circles: the compiled proposal
    # and the numpy one feed the same filter; iterate for iterate they must agree
    s = SolverSettings(method=method, max_iterations=60, margin=0.005)
    rng = np.random.default_rng(3)
    compared = qp = 0
    for arm, q0, targets in random_problems(seed=11, count=25):
        reach = sum(arm.lengths)
        circles = tuple(Circle(tuple(rng.uniform(-reach, reach, 2)),
                               float(rng.uniform(0.01, 0.04))) for _ in range(2))
        geo = geometry(arm, circles)
        if clearance_at(geo, np.clip(q0, arm.lower, arm.upper)) < s.margin:
            continue
        holds = [k for k, t in enumerate(targets) if t.position is None]
        f_fast = ConstraintFilter(geo, s, holds)
        f_ref = ConstraintFilter(geo, s, holds)
        fast = iterate(arm, q0, targets, s, f_fast, record_path=True)
        ref = iterate(arm, q0, targets, s, f_ref, record_path=True, compiled=False)
        assert fast.status == ref.status
        assert fast.iterations == ref.iterations
        np.testing.assert_allclose(fast.path, ref.path, atol=1e-8)
        compared += 1
        qp += f_fast.qp_solves
    assert compared >= 10 and qp > 0  # the QP path was compared too
