"""The planner: collision-free IK restarts, RRT-Connect, shortcutting, and the solve fallback."""

from __future__ import annotations

import numpy as np

from armctl.kinematics.avoidance import filter_for, local_solve
from armctl.kinematics.clearance import geometry, min_clearance, path_clearance
from armctl.kinematics.fk import forward
from armctl.kinematics.model import Arm
from armctl.kinematics.obstacles import Circle, HalfPlane, Segment
from armctl.kinematics.planning import Budget, Space, edge_free, plan, rrt_connect, shortcut
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.solve import Problem, solve
from armctl.kinematics.targets import Target

ARM = Arm.serial([0.1] * 4, [(-2.6, 2.6)] * 4, [0.004] * 4)
DESK = HalfPlane((0.0, -0.02), (0.0, 1.0))
WALL = Segment((0.24, -0.02), (0.24, 0.08), 0.005)
START = (1.1, -0.2, -1.5, -0.9)  # the hand low, on the near side of the wall
BEHIND = (Target(3, (0.30, 0.02)),)
S = SolverSettings(margin=0.01, seed=3)


def make(geo, targets=BEHIND):
    return lambda seed, s: local_solve(geo, seed, targets, s)


def test_a_target_behind_a_wall_is_reached_by_a_planned_collision_free_path():
    p = Problem(ARM, START, BEHIND, S, (DESK, WALL))
    r = solve(p, path=True)
    assert r.status == "reached" and r.error <= S.tolerance
    assert np.allclose(r.path[0], START) and np.allclose(r.path[-1], r.q)
    geo = geometry(ARM, (DESK, WALL))
    # the whole motion, straight segments included, keeps the margin (to the edge resolution)
    assert path_clearance(geo, r.path) >= S.margin - 2e-4
    assert r.min_clearance == path_clearance(geo, r.path)


def test_the_same_target_without_the_planner_stalls_against_the_wall():
    from armctl.kinematics.ik.loop import iterate

    geo = geometry(ARM, (DESK, WALL))
    run = iterate(ARM, np.array(START), BEHIND, S, step_filter=filter_for(geo, S))
    assert run.status != "reached"


def test_rrt_connect_returns_a_straight_line_when_one_is_free():
    geo = geometry(ARM, (Circle((-0.3, -0.3), 0.02),))
    a, b = np.zeros(4), np.array([0.5, 0.2, -0.3, 0.1])
    path = rrt_connect(Space(geo, 0.01, a), a, [b], np.random.default_rng(0), Budget(100))
    assert path is not None and len(path) == 2


def test_shortcut_keeps_the_ends_and_every_edge_free():
    geo = geometry(ARM, (DESK, WALL))
    rng = np.random.default_rng(1)
    start = np.array(START)
    p = plan(ARM, start, BEHIND, (DESK, WALL), S, make(geo))
    assert p.status == "reached"
    zigzag = np.vstack([p.path[:1], p.path[:1] + 0.01, p.path[1:]])  # a detour to remove
    # The detour itself is free, so the shortcut has something to remove.
    assert edge_free(geo, zigzag[0], zigzag[1], S.margin)
    assert edge_free(geo, zigzag[1], zigzag[2], S.margin)
    short = shortcut(Space(geo, S.margin, start), zigzag, rng)
    assert np.allclose(short[0], zigzag[0]) and np.allclose(short[-1], zigzag[-1])
    assert len(short) < len(zigzag)
    assert all(edge_free(geo, a, b, S.margin) for a, b in zip(short[:-1], short[1:],
                                                             strict=True))


def test_no_collision_free_solution_ends_blocked_within_the_node_budget():
    ring = tuple(Circle((0.30 + 0.05 * np.cos(a), 0.05 * np.sin(a)), 0.03)
                 for a in np.linspace(0, 2 * np.pi, 8, endpoint=False))  # a cage round it
    p = plan(ARM, np.array([1.5, 0.5, 0.5, 0.5]), (Target(3, (0.30, 0.0)),), ring,
             SolverSettings(margin=0.01, plan_nodes=300),
             make(geometry(ARM, ring), (Target(3, (0.30, 0.0)),)))
    assert p.status == "blocked" and p.path is None
    assert min_clearance(ARM, p.q, ring) >= 0.01 - 1e-9  # its best pose is collision-free


def test_planned_goals_are_collision_free_and_reach_the_target():
    obstacles = (DESK, WALL)
    p = plan(ARM, np.array(START), BEHIND, obstacles, S, make(geometry(ARM, obstacles)))
    tip = forward(ARM, p.q).tips[3]
    assert np.linalg.norm(tip - np.array(BEHIND[0].position)) <= S.tolerance
    assert min_clearance(ARM, p.q, obstacles) >= S.margin
