"""`solve_batch`: the seeded batch kernel keeps the single solve's status semantics, and agrees
with its numpy reference; the unseeded kernel path still equals the numpy loop row for row."""

from __future__ import annotations

import math

import numpy as np
import pytest

from armctl.kinematics.batch import seed_reference, solve_batch
from armctl.kinematics.fk import forward
from armctl.kinematics.ik import kernel
from armctl.kinematics.model import Arm
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.solve import solve_free
from armctl.kinematics.targets import Target

TOL = SolverSettings().tolerance


def random_chain(rng: np.random.Generator, n: int, free_base: bool) -> Arm:
    lengths = rng.uniform(0.03, 0.15, n)
    limits = [(-math.inf, math.inf) if free_base else (-2.0, 2.0)]
    limits += [(-2.6, 2.6) if rng.random() < 0.7 else (-math.inf, math.inf)] * (n - 1)
    return Arm.serial(list(lengths), limits, base=tuple(rng.uniform(-0.05, 0.05, 2)))


def goals_for(arm: Arm, rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Tips of random poses inside the limits, and as many points 10–60 % beyond the reach."""
    lo, hi = np.maximum(arm.lower, -math.pi), np.minimum(arm.upper, math.pi)
    near = np.array([forward(arm, rng.uniform(lo, hi)).tips[-1] for _ in range(count)])
    angle = rng.uniform(-math.pi, math.pi, count)
    dist = rng.uniform(1.1, 1.6, count) * arm.reach
    far = np.asarray(arm.base) + np.c_[dist * np.cos(angle), dist * np.sin(angle)]
    return near, far


def check_row_semantics(arm: Arm, xy: np.ndarray, q0: np.ndarray, s: SolverSettings) -> None:
    """What a user may rely on for each row, against a single solve of that target from q0."""
    batch = solve_batch(arm, xy, q0, s)
    for i, (x, y) in enumerate(xy):
        single = solve_free(arm, q0[i], [Target(arm.n - 1, (x, y))], s)
        q = batch.q[i]
        assert np.all(q >= arm.lower) and np.all(q <= arm.upper)
        tip = forward(arm, q).tips[-1]
        assert batch.error[i] == pytest.approx(math.hypot(x - tip[0], y - tip[1]), abs=1e-12)
        assert batch.error[i] <= single.error + TOL  # seeding never makes a row worse
        if single.status == "reached":
            assert batch.status[i] == "reached"
        if batch.status[i] == "reached":
            assert batch.error[i] <= TOL
        else:
            assert batch.status[i] == single.status


def test_seeded_rows_reach_within_tolerance_or_rest_stretched_at_the_true_distance() -> None:
    rng = np.random.default_rng(5)
    s = SolverSettings()
    for n in (2, 3, 4, 6):
        arm = random_chain(rng, n, free_base=True)
        near, far = goals_for(arm, rng, 15)
        q0 = rng.uniform(-1.0, 1.0, (30, n))
        xy = np.vstack([near, far])
        check_row_semantics(arm, xy, q0, s)
        batch = solve_batch(arm, far, q0[15:], s)
        gap = np.hypot(*(far - np.asarray(arm.base)).T) - arm.reach
        assert np.all(batch.status == "unreachable")
        np.testing.assert_allclose(batch.error, gap, atol=1e-6)  # stretched toward the target
        assert np.all(solve_batch(arm, near, q0[:15], s).status == "reached")


def test_seeded_rows_keep_the_semantics_with_a_limited_base_joint() -> None:
    # a limited base can forbid the seed's aim: the refine, or the solve from q0, takes over
    rng = np.random.default_rng(9)
    for n in (3, 5):
        arm = random_chain(rng, n, free_base=False)
        near, far = goals_for(arm, rng, 12)
        check_row_semantics(arm, np.vstack([near, far]), rng.uniform(-1.0, 1.0, (24, n)),
                            SolverSettings())


def test_compiled_seeded_batch_agrees_with_its_numpy_reference_row_for_row() -> None:
    rng = np.random.default_rng(21)
    s = SolverSettings()
    iterations, statuses = [], set()
    for n, free_base in ((2, True), (3, True), (3, False), (5, False), (7, True)):
        arm = random_chain(rng, n, free_base)
        near, far = goals_for(arm, rng, 10)
        xy = np.vstack([near, far])
        q0 = rng.uniform(-1.5, 1.5, (xy.shape[0], n))
        fast = solve_batch(arm, xy, q0, s, compiled=True)
        ref = solve_batch(arm, xy, q0, s, compiled=False)
        np.testing.assert_array_equal(fast.status, ref.status)
        np.testing.assert_array_equal(fast.iterations, ref.iterations)
        np.testing.assert_allclose(fast.q, ref.q, atol=1e-9)
        np.testing.assert_allclose(fast.error, ref.error, atol=1e-12)
        iterations += list(fast.iterations)
        statuses |= set(fast.status)
    # exact seeds, refined seeds and unreachable rows were all compared
    assert 0 in iterations and max(iterations) > 0 and {"reached", "unreachable"} <= statuses


def test_rows_shared_out_to_threads_come_back_each_solved_once_and_as_on_one_thread() -> None:
    from armctl.kinematics.ik.batch_kernel import solve_many_seeded

    rng = np.random.default_rng(3)
    arm = random_chain(rng, 4, free_base=False)  # some rows refine, some fall back to q0
    near, far = goals_for(arm, rng, 700)
    xy = np.vstack([near, far])
    q0 = rng.uniform(-1.0, 1.0, (xy.shape[0], 4))
    geo, prm = kernel.arm_geometry(arm), kernel.kernel_params(arm, SolverSettings())
    one = solve_many_seeded(geo, xy, prm, q0, threads=1)
    for threads in (2, 3):  # 1400 rows: several chunks of 256 each way
        many = solve_many_seeded(geo, xy, prm, q0, threads=threads)
        for a, b in zip(one, many, strict=True):
            np.testing.assert_array_equal(a, b)
    assert set(one[0]) == {0, 1} and np.all(np.isfinite(one[1]))


def test_the_seed_is_the_closed_form_on_the_start_elbow_unwrapped_next_to_the_start() -> None:
    arm = Arm.serial([0.1, 0.1, 0.1], [(-math.inf, math.inf)] + [(-2.6, 2.6)] * 2)
    target = (0.12, 0.15)
    for elbow in (0.4, -0.4):
        q0 = np.array([2.0 * math.pi + 0.2, elbow, 0.1])  # the base one turn around
        q = seed_reference(arm, q0, target)
        np.testing.assert_allclose(forward(arm, q).tips[-1], target, atol=1e-12)
        assert np.sign(q[1]) == np.sign(elbow)
        assert abs(q[0] - q0[0]) <= math.pi
        aim = math.atan2(target[1], target[0])  # the last link points along base→target
        assert math.remainder(float(np.sum(q)) - aim, 2.0 * math.pi) == pytest.approx(0.0)
        row = solve_batch(arm, np.array([target]), q0)
        assert row.iterations[0] == 0 and row.status[0] == "reached"
        np.testing.assert_allclose(row.q[0], q, atol=1e-12)


def test_unseeded_kernel_path_matches_the_numpy_loop_row_for_row() -> None:
    # the chain fast path of the kernel in parallel (what solve_batch runs without a seed, e.g.
    # for transpose or another link's tip) gives what the reference loop gives, out of reach too
    arm = Arm.serial([0.1, 0.08, 0.06, 0.04], [(-math.inf, math.inf)] + [(-2.6, 2.6)] * 3)
    rng = np.random.default_rng(11)
    goals = np.array([forward(arm, rng.uniform(-2.6, 2.6, 4)).tips[-1] * rng.choice([1.0, 1.6])
                      for _ in range(40)])
    q0 = np.array([0.3, 0.3, 0.3, 0.3])
    s = SolverSettings()
    codes, q, error, iterations = kernel.kernel_solve_many(
        arm, goals, 3, np.ascontiguousarray(np.broadcast_to(q0, (40, 4))), s)
    status = np.asarray(kernel.STATUS_NAMES)[codes]
    assert set(status) == {"reached", "unreachable"}
    for i, (x, y) in enumerate(goals):
        ref = solve_free(arm, q0, [Target(3, (x, y))], s, compiled=False)
        assert status[i] == ref.status and iterations[i] == ref.iterations
        np.testing.assert_allclose(q[i], ref.q, atol=1e-9)


def test_another_links_tip_is_solved_unseeded_like_a_single_solve() -> None:
    arm = Arm.serial([0.1, 0.08, 0.06], [(-2.6, 2.6)] * 3)
    goals = np.array([[0.1, 0.1], [0.0, 0.17], [0.4, 0.0]])
    q0 = np.array([0.3, 0.3, 0.3])
    batch = solve_batch(arm, goals, q0, link=1)
    for i, (x, y) in enumerate(goals):
        single = solve_free(arm, q0, [Target(1, (x, y))], SolverSettings())
        assert batch.status[i] == single.status
        np.testing.assert_allclose(batch.q[i], single.q, atol=1e-12)
