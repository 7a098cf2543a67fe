"""The four IK methods and the loop: reached, unreachable at rest, stalled, limits, holds,
orientation, several targets, and the step-filter seam obstacle avoidance plugs into."""

from __future__ import annotations

import math

import numpy as np
import pytest

from armctl.kinematics.fk import forward
from armctl.kinematics.ik import StepContext, ik_step, iterate
from armctl.kinematics.model import Arm
from armctl.kinematics.settings import METHODS, SolverSettings
from armctl.kinematics.solve import Problem, solve, solve_free
from armctl.kinematics.targets import Target

LIMITED = Arm.serial([0.1, 0.1, 0.06], [(-math.inf, math.inf), (-2.6, 2.6), (-2.6, 2.6)])


def reachable_targets(arm: Arm, count: int, seed: int) -> list[tuple[float, float]]:
    """Tips of random poses, short of the singular rim (where transpose crawls)."""
    rng = np.random.default_rng(seed)
    lo = np.maximum(arm.lower, -math.pi)
    hi = np.minimum(arm.upper, math.pi)
    out: list[tuple[float, float]] = []
    while len(out) < count:
        tip = forward(arm, rng.uniform(lo, hi)).tips[-1]
        if np.hypot(*tip) < 0.95 * arm.reach:
            out.append((float(tip[0]), float(tip[1])))
    return out


@pytest.mark.parametrize("method", METHODS)
def test_every_method_reaches_reachable_targets_within_tolerance(method: str) -> None:
    s = SolverSettings(method=method, max_iterations=2000)
    q0 = np.array([0.3, 0.3, 0.3])
    for xy in reachable_targets(LIMITED, 15, seed=4):
        run = solve_free(LIMITED, q0, [Target(2, xy)], s)
        assert run.status == "reached", (method, xy, run)
        assert np.hypot(*(forward(LIMITED, run.q).tips[-1] - xy)) <= s.tolerance


@pytest.mark.parametrize("method", ["dls", "sdls", "pinv"])
def test_unreachable_target_ends_stretched_toward_it_at_rest(method: str) -> None:
    arm = Arm.serial([0.1, 0.1, 0.06])
    target = (0.3, -0.25)
    run = iterate(arm, np.array([0.2, 0.4, 0.4]), [Target(2, target)],
                  SolverSettings(method=method, max_iterations=1000), record_path=True)
    assert run.status == "unreachable"
    gap = math.hypot(*target) - arm.reach
    assert run.error == pytest.approx(gap, abs=1e-3)
    # at rest: the last step is below 1e-6 rad, the arm points at the target, straight
    assert np.max(np.abs(run.path[-1] - run.path[-2])) < 1e-6
    if method == "pinv":
        return  # undamped: it halts near, not at, the stretched pose (within the 1 mm above)
    assert abs(run.q[1]) < 0.02 and abs(run.q[2]) < 0.02
    tip = forward(arm, run.q).tips[-1]
    assert math.atan2(tip[1], tip[0]) == pytest.approx(math.atan2(target[1], target[0]), abs=0.02)


def test_error_never_grows_from_one_iterate_to_the_next() -> None:
    arm = Arm.serial([0.1, 0.1, 0.06])
    errors: list[float] = []
    target = (0.5, 0.1)

    def record(_: int, q: np.ndarray) -> None:
        errors.append(math.hypot(*(forward(arm, q).tips[-1] - target)))

    iterate(arm, np.array([1.0, 1.0, 1.0]), [Target(2, target)], SolverSettings(),
            on_iterate=record)
    assert len(errors) > 3
    assert all(b <= a + 1e-12 for a, b in zip(errors, errors[1:], strict=False))


def test_too_few_iterations_is_stalled_not_reached() -> None:
    run = iterate(LIMITED, np.zeros(3), [Target(2, (0.0, 0.2))],
                  SolverSettings(max_iterations=2))
    assert run.status == "stalled" and run.iterations == 2 and run.error > 1e-3


@pytest.mark.parametrize("method", METHODS)
def test_joint_limits_hold_on_every_iterate(method: str) -> None:
    arm = Arm.serial([0.1, 0.1, 0.1], [(-0.5, 0.5), (-0.3, 0.3), (0.0, 1.0)])
    seen: list[np.ndarray] = []
    iterate(arm, np.array([0.0, 0.0, 0.5]), [Target(2, (-0.1, 0.25))],
            SolverSettings(method=method, max_iterations=200),
            on_iterate=lambda _, q: seen.append(q.copy()))
    path = np.array(seen)
    assert np.all(path >= arm.lower) and np.all(path <= arm.upper)


def test_a_joint_at_its_limit_does_not_stop_the_free_joints() -> None:
    # joint 1 starts at its upper limit and the straight-line direction pushes it further;
    # the other joints must still bring the tip to the (reachable) target
    arm = Arm.serial([0.1, 0.1, 0.1], [(-3.0, 3.0), (-1.0, 0.2), (-2.5, 2.5)])
    q0 = np.array([0.0, 0.2, 0.0])
    goal = forward(arm, np.array([0.6, 0.2, 1.2])).tips[-1]
    run = iterate(arm, q0, [Target(2, tuple(goal))], SolverSettings())
    assert run.status == "reached"


def test_hold_target_keeps_that_tip_where_it_started() -> None:
    arm = Arm.serial([0.1, 0.1, 0.1, 0.1])
    q0 = np.array([0.4, 0.4, 0.4, 0.4])
    held = forward(arm, q0).tips[1].copy()
    run = iterate(arm, q0, [Target(1), Target(3, (0.1, 0.25))], SolverSettings(method="sdls"))
    assert run.status == "reached"
    np.testing.assert_allclose(forward(arm, run.q).tips[1], held, atol=1e-4)


def test_two_tips_reach_two_targets_at_once() -> None:
    # a Y-shaped tree: two hands on one upper arm
    from armctl.kinematics.model import Link

    arm = Arm((Link("upper", 0.1), Link("left", 0.08, 0), Link("right", 0.08, 0)))
    q_goal = np.array([0.7, 0.9, -0.8])
    tips = forward(arm, q_goal).tips
    targets = [Target(1, tuple(tips[1])), Target(2, tuple(tips[2]))]
    run = iterate(arm, np.array([0.1, 0.3, -0.3]), targets, SolverSettings())
    assert run.status == "reached"
    np.testing.assert_allclose(forward(arm, run.q).tips[1:], tips[1:], atol=1e-4)


def test_orientation_target_points_the_hand_with_the_spare_joint() -> None:
    arm = Arm.serial([0.1, 0.08, 0.06, 0.04])
    run = iterate(arm, np.array([0.2, 0.4, 0.4, 0.2]),
                  [Target(3, (0.16, 0.04), orientation=-math.pi / 2)], SolverSettings())
    assert run.status == "reached"
    pose = forward(arm, run.q)
    np.testing.assert_allclose(pose.tips[3], (0.16, 0.04), atol=1e-4)
    assert math.remainder(pose.angles[3] + math.pi / 2, 2 * math.pi) == pytest.approx(0, abs=1e-4)


def test_ik_step_moves_toward_the_target_and_stays_inside_limits() -> None:
    arm = Arm.serial([0.1, 0.1], [(-1.0, 1.0), (0.0, 0.5)])
    q = np.array([0.0, 0.5])
    target = (0.0, 0.2)
    before = np.hypot(*(forward(arm, q).tips[-1] - target))
    q1 = ik_step(arm, q, [Target(1, target)], SolverSettings())
    assert arm.within_limits(q1)
    assert np.hypot(*(forward(arm, q1).tips[-1] - target)) < before


def test_step_filter_sees_the_task_and_its_step_is_scaled_uniformly_and_clipped() -> None:
    arm = Arm.serial([0.1, 0.1, 0.1], [(-1.0, 1.0)] * 3)
    seen: list[StepContext] = []

    def huge(ctx: StepContext) -> np.ndarray:
        seen.append(ctx)
        return np.array([10.0, -5.0, 0.0])

    s = SolverSettings(max_step=0.2)
    q1 = ik_step(arm, np.zeros(3), [Target(2, (0.1, 0.2))], s, step_filter=huge)
    ctx = seen[0]
    assert ctx.jacobian.shape == (2, 3) and ctx.dq_task.shape == (3,)
    assert np.linalg.norm(ctx.error) <= s.max_error + 1e-12  # the clamped error
    # uniform scaling keeps the direction (2:-1), the max step is 0.2
    np.testing.assert_allclose(q1, [0.2, -0.1, 0.0])


def test_a_filter_that_refuses_to_move_brings_the_arm_to_rest() -> None:
    run = iterate(LIMITED, np.zeros(3), [Target(2, (0.0, 0.2))], SolverSettings(),
                  step_filter=lambda ctx: np.zeros(3))
    assert run.status == "unreachable" and run.iterations == 1


def test_solve_reports_the_design_json_fields() -> None:
    p = Problem(LIMITED, (0.3, 0.3, 0.3), (Target(2, (0.1, 0.15)),), name="p")
    out = solve(p, path=True).to_json()
    assert set(out) == {"name", "status", "q", "error", "orientation_error", "iterations",
                        "min_clearance", "time_ms", "cut_short", "path"}
    assert out["status"] == "reached" and out["min_clearance"] is None
    assert out["path"][0] == [0.3, 0.3, 0.3] and out["path"][-1] == out["q"]
    assert "path" not in solve(p).to_json()


def test_obstacle_problem_goes_to_avoidance_or_says_it_is_missing() -> None:
    import importlib.util

    from armctl.errors import InputError
    from armctl.kinematics.obstacles import Circle

    p = Problem(LIMITED, (0.3, 0.3, 0.3), (Target(2, (0.1, 0.15)),),
                obstacles=(Circle((0.3, 0.3), 0.02),))
    if importlib.util.find_spec("armctl.kinematics.avoidance") is None:
        with pytest.raises(InputError, match="obstacle avoidance is not available"):
            solve(p)
    else:
        assert solve(p).min_clearance is not None


@pytest.mark.parametrize("target", [Target(2, (math.nan, 0.1)), Target(2, (0.1, 0.1), math.inf),
                                    Target(5, (0.1, 0.1))])
def test_problem_rejects_targets_that_are_not_numbers_or_not_links(target: Target) -> None:
    from armctl.errors import InputError

    with pytest.raises(InputError):
        Problem(LIMITED, (0.0, 0.0, 0.0), (target,))
