"""Avoidance modes: the constraint filter's guarantee, the null-space filter, statuses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from armctl.kinematics.avoidance import (
    ConstraintFilter,
    NullspaceFilter,
    filter_for,
    make_step_filter,
)
from armctl.kinematics.clearance import geometry, min_clearance, path_clearance
from armctl.kinematics.fk import forward
from armctl.kinematics.ik.loop import ik_step, iterate
from armctl.kinematics.model import Arm, Link
from armctl.kinematics.obstacles import Circle, HalfPlane
from armctl.kinematics.planning import drag
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.solve import Problem, solve
from armctl.kinematics.targets import Target

ARM = Arm.serial([0.1] * 4, [(-2.6, 2.6)] * 4, [0.004] * 4)
START = (0.0, 0.3, 0.3, 0.3)
CUP = Circle((0.20, 0.20), 0.04)  # on the straight way from the start tip to the target
TARGET = (Target(3, (0.0, 0.30)),)
MARGIN = 0.01


def settings(mode: str = "constraint", **kw) -> SolverSettings:
    return SolverSettings(avoidance=mode, margin=MARGIN, **kw)


def clearances_of(mode: str, cup: Circle = CUP) -> tuple[list[float], object]:
    seen: list[float] = []
    filt = make_step_filter(ARM, (cup,), settings(mode))
    run = iterate(ARM, np.array(START), TARGET, settings(mode), step_filter=filt,
                  on_iterate=lambda _k, q: seen.append(min_clearance(ARM, q, (cup,))))
    return seen, run


def swept_clearance(mode: str, cup: Circle = CUP) -> float:
    """The clearance along the iterates as a robot would follow them (straight joint-space
    segments between them): plain dls's far-reaching steps may jump over the cup."""
    filt = make_step_filter(ARM, (cup,), settings(mode))
    run = iterate(ARM, np.array(START), TARGET, settings(mode), step_filter=filt,
                  record_path=True)
    return path_clearance(geometry(ARM, (cup,)), run.path)


def at_rest(arm: Arm, q: np.ndarray, problem: Problem) -> bool:
    """50 more control cycles move the tip by less than 1 mm (a redundant arm may still glide
    slowly through poses with the same error; that is convergence, not chatter)."""
    filt = make_step_filter(arm, problem.obstacles, problem.solver)
    q0 = q
    for _ in range(50):
        q = ik_step(arm, q, problem.targets, problem.solver, step_filter=filt)
    tip_moved = np.linalg.norm(forward(arm, q).tips[-1] - forward(arm, q0).tips[-1])
    return bool(tip_moved < 1e-3)


def test_make_step_filter_picks_the_mode():
    assert isinstance(make_step_filter(ARM, (CUP,), settings()), ConstraintFilter)
    assert isinstance(make_step_filter(ARM, (CUP,), settings("nullspace")), NullspaceFilter)
    assert make_step_filter(ARM, (CUP,), settings("none")) is None


def test_plain_ik_cuts_through_the_cup_but_constraint_keeps_the_margin_on_every_iterate():
    assert swept_clearance("none") < 0.0  # the scene really is a squeeze
    kept, _ = clearances_of("constraint")
    assert min(kept) >= MARGIN - 1e-9  # the local solve alone presses against the cup...
    r = solve(Problem(ARM, START, TARGET, settings(), (CUP,)), path=True)
    assert r.status == "reached" and r.error <= 1e-4  # ...the planner finds the way round
    assert r.min_clearance >= MARGIN - 2e-4
    assert np.allclose(r.path[0], START) and np.allclose(r.path[-1], r.q)


def test_nullspace_keeps_farther_from_the_cup_than_plain_ik():
    elbow_cup = Circle((0.08, 0.16), 0.02)  # the plain path grazes it with the forearm
    pushed, run = clearances_of("nullspace", elbow_cup)
    assert swept_clearance("nullspace", elbow_cup) > swept_clearance("none", elbow_cup) + 3e-3
    assert run.status == "reached"


def test_pressing_into_an_obstacle_neither_creeps_nor_chatters():
    """A target inside the cup pulls the arm against it for many cycles: the true clearance
    never drops below the margin and the steps die out."""
    inside = (Target(3, (0.20, 0.20)),)
    s = settings()
    filt = make_step_filter(ARM, (CUP,), s)
    q = np.array(START)
    steps, clear = [], []
    for _ in range(600):
        q_next = ik_step(ARM, q, inside, s, step_filter=filt)
        steps.append(float(np.max(np.abs(q_next - q))))
        clear.append(min_clearance(ARM, q_next, (CUP,)))
        q = q_next
    assert min(clear) >= MARGIN - 1e-9
    assert max(steps[-100:]) < 1e-5
    assert clear[-1] < MARGIN + 3e-3  # it is pressed against the cup, not shying away


def test_desk_and_self_collision_are_constraints_too():
    desk = HalfPlane((0.0, -0.02), (0.0, 1.0))
    s = settings()
    target = (Target(3, (0.25, -0.10)),)  # below the desk: unreachable without going through
    filt = make_step_filter(ARM, (desk,), s)
    seen: list[float] = []
    iterate(ARM, np.array([0.3, 0.3, 0.3, 0.3]), target, s, step_filter=filt,
            on_iterate=lambda _k, q: seen.append(min_clearance(ARM, q, (desk,))))
    assert min(seen) >= MARGIN - 1e-9  # includes the arm's own non-adjacent links


def test_inside_an_obstacle_is_blocked_at_the_nearest_touch():
    target = (0.21, 0.20)  # 1 cm from the cup's centre
    p = Problem(ARM, START, (Target(3, target),), settings(), (CUP,), "inside")
    r = solve(p, path=True)
    assert r.status == "blocked"
    best = CUP.radius + MARGIN + ARM.radii[3] - 0.01  # the tip touching the margin nearest it
    assert best - 1e-4 <= r.error <= best + 5e-3
    assert r.min_clearance >= MARGIN - 2e-4
    assert at_rest(ARM, r.q, p)


def test_out_of_reach_is_unreachable_and_stretched_toward_it():
    p = Problem(ARM, START, (Target(3, (0.45, 0.25)),), settings(), (Circle((0.1, -0.2), 0.03),))
    r = solve(p)
    assert r.status == "unreachable"
    assert r.error == pytest.approx(math.hypot(0.45, 0.25) - 0.4, abs=2e-3)


def test_locked_tip_of_a_tree_stays_put_while_the_other_hand_moves():
    tree = Arm((Link("trunk", 0.12, -1, -2.6, 2.6, 0.004),
                Link("left1", 0.10, 0, -2.6, 2.6, 0.004), Link("left2", 0.08, 1, -2.6, 2.6, 0.004),
                Link("right1", 0.10, 0, -2.6, 2.6, 0.004),
                Link("right2", 0.08, 3, -2.6, 2.6, 0.004)))
    start = (0.6, 0.8, 0.5, -0.8, -0.5)
    p = Problem(tree, start, (Target(4, (0.19, -0.085)), Target(2, None)), settings(),
                (Circle((0.26, -0.06), 0.025),))
    r = solve(p, path=True)
    assert r.status == "reached"
    home = forward(tree, np.array(start)).tips[2]
    drift = max(float(np.linalg.norm(forward(tree, a + s * (b - a)).tips[2] - home))
                for a, b in zip(r.path[:-1], r.path[1:], strict=True)
                for s in np.linspace(0, 1, 11))
    assert drift <= 1e-3


def test_a_drag_dodges_a_cup_that_moves_toward_the_arm():
    """The target is held still while a cup slides into the forearm: the arm gives way."""
    arm = Arm.serial([0.12, 0.10, 0.08], [(-2.6, 2.6)] * 3, [0.005] * 3)
    q0 = np.array([0.2, 0.4, 0.4])
    tip = forward(arm, q0).tips[-1]
    cup = Circle((0.30, 0.08), 0.03, velocity=(-0.08, 0.0))
    frames = [(Target(2, (float(tip[0]), float(tip[1]))),)] * 120
    plain = drag(arm, q0, frames, (cup,), settings("none"), 0.01, lambda g, s: None)
    assert plain.clearance.min() < 0.0  # standing still, the arm is hit
    run = drag(arm, q0, frames, (cup,), settings(), 0.01, filter_for)
    assert run.clearance.min() > 0.0
    assert run.clearance.min() >= MARGIN - 0.08 * 0.01 - 1e-9  # at most one frame's motion in


def test_moving_obstacle_problem_reports_clearance_at_each_iterates_time():
    arm = Arm.serial([0.12, 0.10, 0.08], [(-2.6, 2.6)] * 3, [0.005] * 3)
    cup = Circle((0.32, 0.10), 0.03, velocity=(-0.08, 0.0))
    p = Problem(arm, (0.2, 0.4, 0.4), (Target(2, (0.18, 0.18)),), settings(), (cup,))
    r = solve(p, path=True)
    assert r.status == "reached"
    assert r.min_clearance is not None and r.min_clearance > 0.0
    assert geometry(arm, (cup,)).pairs > 0
