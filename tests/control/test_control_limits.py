"""The command's motion (Ruckig): never faster, harder or jerkier than configured, reaches the
goal, follows a planner's segment on its straight line, brakes without going back, and stays
inside the joint limits."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from armctl.control.limits import MotionLimits
from armctl.control.motion import Shaper
from armctl.errors import InputError

LOWER = np.full(3, -2.6)
UPPER = np.full(3, 2.6)
DT = 0.01


def derivatives(path: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    v = np.diff(path, axis=0) / DT
    a = np.diff(v, axis=0) / DT
    return v, a, np.diff(a, axis=0) / DT


def within(path: np.ndarray, limits: MotionLimits, slack: float = 1e-6) -> None:
    v, a, j = derivatives(path)
    assert np.all(np.abs(v) <= limits.max_speed * (1 + slack) + 1e-9)
    assert np.all(np.abs(a) <= limits.max_accel * (1 + slack) + 1e-6)
    # A sampled jerk-limited trajectory: the jerk over one cycle is the mean of the true jerk.
    assert np.all(np.abs(j) <= limits.max_jerk * (1 + slack) + 1e-4)


def test_reaches_the_goal_within_speed_accel_and_jerk():
    limits = MotionLimits.of(3, [1.5, 1.0, 3.0], 8.0, 50.0)
    goal = np.array([2.0, -1.0, 0.3])
    shaper = Shaper(limits, DT, LOWER, UPPER)
    path = [shaper.q]
    for _ in range(1000):
        step = shaper.toward(goal)
        path.append(step.q)
        if step.arrived:
            break
    assert step.arrived
    np.testing.assert_allclose(path[-1], goal, atol=1e-9)
    within(np.array(path), limits)


def test_a_goal_that_moves_every_cycle_is_followed_within_the_limits():
    """Teleop: the goal jumps about; the command never breaks a limit, whatever it does."""
    limits = MotionLimits.of(3, 1.5, 8.0, 50.0)
    rng = np.random.default_rng(3)
    shaper = Shaper(limits, DT, LOWER, UPPER)
    goal = np.zeros(3)
    path = [shaper.q]
    for k in range(600):
        if k % 7 == 0:
            goal = rng.uniform(-2.0, 2.0, 3)
        path.append(shaper.toward(goal).q)
    within(np.array(path), limits)


def test_goal_outside_limits_is_clamped():
    limits = MotionLimits.of(3, 5.0, 50.0, 500.0)
    shaper = Shaper(limits, DT, LOWER, UPPER)
    for _ in range(500):
        q = shaper.toward(np.array([9.0, -9.0, 0.0])).q
    np.testing.assert_allclose(q, [2.6, -2.6, 0.0])


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=3, max_size=3),
       st.lists(st.floats(-5, 5), min_size=3, max_size=3))
def test_any_goal_stays_in_limits_and_speed(q0, goal):
    limits = MotionLimits.of(3, 2.0, 10.0, 50.0)
    shaper = Shaper(limits, DT, LOWER, UPPER)
    shaper.reset(np.array(q0))
    for _ in range(20):
        step = shaper.toward(np.array(goal))
        assert np.all(step.q >= LOWER) and np.all(step.q <= UPPER)
        assert np.all(np.abs(step.velocity) <= 2.0 + 1e-9)


def test_along_stays_on_the_segment_and_lands_on_its_end():
    limits = MotionLimits.of(3, [1.5, 1.0, 3.0], 8.0, 50.0)
    start, goal = np.array([0.2, -0.4, 1.0]), np.array([1.4, 0.3, -0.5])
    shaper = Shaper(limits, DT, LOWER, UPPER)
    shaper.reset(start)
    u = (goal - start) / np.linalg.norm(goal - start)
    path = [start]
    for _ in range(1000):
        step = shaper.along(goal)
        along = step.q - start
        np.testing.assert_allclose(along - (along @ u) * u, 0.0, atol=1e-5)  # on the line
        path.append(step.q)
        if step.arrived:
            break
    np.testing.assert_allclose(path[-1], goal, atol=1e-9)
    within(np.array(path), limits)


def test_brake_stops_ahead_without_going_back():
    limits = MotionLimits.of(3, 1.5, 8.0, 50.0)
    shaper = Shaper(limits, DT, LOWER, UPPER)
    for _ in range(50):
        shaper.toward(np.array([2.0, 2.0, 2.0]))
    moving = shaper.velocity
    assert np.all(moving > 0.5)
    path = [shaper.q]
    for _ in range(200):
        path.append(shaper.brake().q)
    path = np.array(path)
    assert np.all(np.diff(path, axis=0) >= -1e-12)  # never back toward where the stop was asked
    np.testing.assert_allclose(shaper.velocity, 0.0, atol=1e-9)
    within(path, limits)


def test_bad_limits_are_refused():
    with pytest.raises(InputError, match="max_speed"):
        MotionLimits.of(3, 0.0, 1.0)
    with pytest.raises(InputError, match="max_accel"):
        MotionLimits.of(3, 1.0, float("nan"))
    with pytest.raises(InputError, match="max_jerk"):
        MotionLimits.of(3, 1.0, 1.0, -5.0)


def test_paced_clock_moves_the_simulated_servos_with_the_wall_clock():
    from armctl.control.session import PacedClock
    from armctl.sim.clock import SimClock

    sim = SimClock(5.0)
    clock = PacedClock(sim)
    before = clock.now()
    clock.sleep(0.002)
    assert clock.now() >= before + 0.002
    assert sim.now() >= before + 0.002  # the servos were advanced to the time waited until


def test_a_segment_asked_for_on_the_move_brakes_first_then_stays_on_its_line():
    limits = MotionLimits.of(3, 1.5, 8.0, 50.0)
    shaper = Shaper(limits, DT, LOWER, UPPER)
    path = [shaper.q]
    for _ in range(40):
        path.append(shaper.toward(np.array([2.0, -1.0, 1.0])).q)
    goal = np.array([-1.0, 1.0, 0.0])
    rest = None
    for _ in range(1000):
        step = shaper.along(goal)
        path.append(step.q)
        if rest is None and not np.any(step.velocity):
            rest = step.q  # braked to rest: the straight segment starts here
        elif rest is not None:
            u = (goal - rest) / np.linalg.norm(goal - rest)
            along = step.q - rest
            np.testing.assert_allclose(along - (along @ u) * u, 0.0, atol=1e-5)
        if step.arrived:
            break
    assert step.arrived and rest is not None
    within(np.array(path), limits)


def test_blend_turns_to_the_next_waypoint_without_stopping_and_lands_on_it():
    limits = MotionLimits.of(3, 1.5, 8.0, 50.0)
    shaper = Shaper(limits, DT, LOWER, UPPER)
    corner, end = np.array([1.0, 0.5, 0.0]), np.array([1.2, 1.5, -0.8])
    path = [shaper.q]
    for _ in range(1000):
        step = shaper.along(corner)
        path.append(step.q)
        if np.linalg.norm(corner - step.q) < 0.2:
            break
    speeds = []
    for _ in range(1000):
        step = shaper.along(end, blend=True)
        path.append(step.q)
        speeds.append(np.max(np.abs(step.velocity)))
        if step.arrived:
            break
    assert step.arrived
    np.testing.assert_allclose(path[-1], end, atol=1e-9)
    # It carried its motion through the turn (no braking to rest first, which takes it down to
    # ~0 before speeding up again) and only slowed down to land.
    peak = int(np.argmax(speeds))
    assert min(speeds[:peak + 1]) > 0.5
    assert np.all(np.diff(speeds[peak:]) <= 1e-9)
    within(np.array(path), limits)
