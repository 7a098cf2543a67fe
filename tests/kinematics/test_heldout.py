"""The held-out scenes of issue 8's hard cases (`armctl.bench.heldout`), the error floor that
ends an impossible target's search early, and the cheap ancestor masks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from armctl.bench import heldout
from armctl.kinematics.clearance import clearance_at, geometry
from armctl.kinematics.fk import forward
from armctl.kinematics.free import free_joints
from armctl.kinematics.model import BASE, Arm, Link
from armctl.kinematics.obstacles import Circle
from armctl.kinematics.planning import Space
from armctl.kinematics.solve import Problem, error_floor, solve
from armctl.kinematics.targets import Target


def _tree() -> Arm:
    links = (Link("trunk", 0.1, BASE, -2.5, 2.5, 0.005),
             Link("a1", 0.07, 0, -2.0, 2.0, 0.005), Link("a2", 0.06, 1, -2.0, 2.0, 0.005),
             Link("b1", 0.08, 0, -2.0, 2.0, 0.005), Link("b2", 0.05, 3, -2.0, 2.0, 0.005))
    return Arm(links)


def test_ancestors_match_the_chains_and_are_shared_read_only():
    arm = _tree()
    anc = arm.ancestors
    for i in range(arm.n):
        assert set(np.flatnonzero(anc[i])) == set(arm.chain(i).tolist())
    assert arm.ancestors is anc  # built once per arm
    with pytest.raises(ValueError):
        anc[0, 0] = False  # a cache every caller shares cannot be written


def test_free_joints_are_those_no_hold_depends_on():
    arm = _tree()
    mask = free_joints(arm, (Target(4, (0.1, 0.1)), Target(2, None)))
    assert mask.tolist() == [False, False, False, True, True]


def test_projection_keeps_the_hold_and_the_limits():
    arm = _tree()
    start = np.array([0.3, 0.5, -0.4, -0.6, 0.2])
    home = forward(arm, start).tips[2]
    space = Space(geometry(arm, ()), 0.002, start, ((2, (float(home[0]), float(home[1]))),))
    rng = np.random.default_rng(3)
    got = [space.project(rng.uniform(arm.lower, arm.upper)) for _ in range(40)]
    ok = [q for q in got if q is not None]
    assert len(ok) >= 25
    for q in ok:
        assert np.linalg.norm(forward(arm, q).tips[2] - home) < 1e-6
        assert arm.within_limits(q)


def test_error_floor_is_a_lower_bound_on_every_collision_free_pose():
    arm = Arm.serial([0.1, 0.08, 0.06], [(-2.6, 2.6)] * 3, [0.006] * 3)
    circle = Circle((0.15, 0.05), 0.03)
    target = Target(2, (0.16, 0.05))  # inside the circle, 1 cm from its centre
    floor = error_floor(arm, (target,), (circle,), 0.002)
    assert floor == pytest.approx(0.006 + 0.002 + 0.03 - 0.01)
    geo = geometry(arm, (circle,))
    rng = np.random.default_rng(0)
    for q in rng.uniform(-2.6, 2.6, (3000, 3)):
        if clearance_at(geo, q) >= 0.002:
            assert np.linalg.norm(forward(arm, q).tips[2] - target.position) >= floor - 1e-12
    far = Target(2, (0.3, 0.0))
    assert error_floor(arm, (far,), (circle,), 0.002) == pytest.approx(0.3 - 0.24)


def test_a_target_inside_a_circle_ends_near_the_floor_and_fast():
    """The answer the search would refine toward is within FLOOR_SLACK of a proven floor, so
    the search stops there: few iterations, and the pose presses against the circle."""
    arm = Arm.serial([0.1, 0.08, 0.06], [(-2.6, 2.6)] * 3, [0.006] * 3)
    circle = Circle((0.15, 0.05), 0.03)
    problem = Problem(arm, (-1.5, 0.5, 0.5), (Target(2, (0.16, 0.05)),),
                      heldout.settings(), (circle,))
    result = solve(problem, path=True)
    floor = error_floor(arm, problem.targets, (circle,), 0.002)
    assert result.status == "blocked"
    assert floor - 3e-4 <= result.error <= floor + 2e-3
    assert heldout.dense_check(arm, (circle,), result.path)[0] >= 0.002 - 2.5e-4


def test_an_out_of_reach_target_behind_a_circle_gets_the_pose_near_the_floor():
    """`armctl bench avoid --seed 3`'s impossible-009: the stretched pose toward the target
    crosses a circle, the global search finds poses bent round it 3 mm above the floor, but
    they lie behind a narrow passage. Tried one by one, each with a sixth of the budget, none
    was connected to the start (the answer stayed 10 mm above the floor); searched for at once,
    they are."""
    from armctl.bench import avoid, scenes

    scene = scenes.generate("impossible", 40, 3)[9]
    settings = avoid.settings_for("constraint")
    problem = Problem(scene.arm, scene.start, scene.targets, settings, scene.obstacles)
    result = solve(problem, path=True)
    floor = error_floor(scene.arm, scene.targets, scene.obstacles, settings.margin)
    assert result.status == "unreachable"
    assert result.error <= floor + 5e-3
    assert result.min_clearance >= settings.margin - 2e-4


def test_a_stretched_pose_against_circles_stays_at_rest_under_the_control_step():
    """`heldout-impossible-beyond-001` (seed 0): stretched toward a target out of reach between
    circles, the constrained step's full steps slid along the boundary and back (0.13 rad, the
    tip 1-5 mm) for ever; a step that would increase the error is now halved, down to none,
    so 50 more control steps from the answer leave the tip where it is."""
    scene = next(s for s in heldout.generate("heldout-impossible", 30, 0)
                 if s.name.endswith("beyond-001"))
    problem = Problem(scene.arm, scene.start, scene.targets, heldout.settings(),
                      scene.obstacles)
    result = solve(problem, path=True)
    assert result.status == "unreachable"
    assert heldout._at_rest(scene, result.q)


def test_dense_check_sees_a_collision_between_clear_waypoints():
    arm = Arm.serial([0.1, 0.1], [(-3.0, 3.0)] * 2, [0.005] * 2)
    circle = Circle((0.0, 0.15), 0.02)  # on the way from pointing along +x to along -x
    path = np.array([[0.0, 0.0], [math.pi - 0.01, 0.0]])
    geo = geometry(arm, (circle,))
    assert min(clearance_at(geo, q) for q in path) > 0.0
    clear, _ = heldout.dense_check(arm, (circle,), path)
    assert clear < 0.0


def test_dense_check_measures_a_held_tip_between_waypoints():
    arm = Arm.serial([0.1, 0.1])
    path = np.array([[0.0, 0.5], [1.0, -0.5]])  # both ends put the tip ... elsewhere
    home = forward(arm, path[0]).tips[1]
    _, drift = heldout.dense_check(arm, (), path, 1, home)
    mid = forward(arm, 0.5 * (path[0] + path[1])).tips[1]
    assert drift >= np.linalg.norm(mid - home) - 1e-9


def test_impossible_scenes_are_seeded_and_start_clear():
    a = heldout.generate("heldout-impossible", 6, seed=4)
    b = heldout.generate("heldout-impossible", 6, seed=4)
    assert [s.name for s in a] == [s.name for s in b]
    assert all(s.start == t.start and s.obstacles == t.obstacles for s, t in zip(a, b, strict=True))
    assert {s.kind for s in a} == set(heldout.IMPOSSIBLE_KINDS)
    for s in a:
        assert clearance_at(geometry(s.arm, s.obstacles), np.array(s.start)) >= heldout.MARGIN
        assert s.arm.n >= 3


@pytest.mark.slow
def test_held_tree_scenes_have_the_issue_shape_and_a_free_target():
    scenes = heldout.generate("heldout-tree", 4, seed=6)
    assert [s.kind for s in scenes] == list(heldout.TREE_KINDS)
    for s in scenes:
        assert 7 <= s.arm.n <= 8 and len(s.obstacles) == 3
        drag, hold = s.targets
        assert hold.position is None and drag.position is not None
        # two branches off link 1
        assert sum(link.parent == 0 for link in s.arm.links) == 2
        p = np.array(drag.position)
        assert all(np.hypot(*(p - np.array(c.center))) > c.radius for c in s.obstacles)
        row = heldout.score(s)
        assert not row["collided"] and row["drift"] <= heldout.HOLD_TOL
