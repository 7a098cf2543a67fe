"""Field goals of the loop on simulated servos: a lossy bus, the commanded stream's limits over
the cycle log, limits narrowed by the calibration."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from armctl.config import default_config
from armctl.control.log import read_log
from armctl.control.session import session
from armctl.hal.calibration import Calibration
from armctl.kinematics.targets import Target
from armctl.sim.faults import Faults


def lossy(seed: int) -> Faults:
    return Faults(drop_status=0.05, seed=seed)


def move_on_a_lossy_bus(seed: int) -> tuple[bool, str, int]:
    config = default_config()
    config = replace(config, bus=replace(config.bus, latency_timer_ms=16.0))
    with session(config, "sim") as ctl:
        ctl.joints.port.chain.set_faults(lossy(seed))
        result = ctl.move_to([Target(2, (0.15, 0.0))], config.control.tolerance, timeout_s=10)
        dropped = ctl.joints.port.chain.stats.dropped_status
    return result.reached, result.reason, dropped


@pytest.mark.parametrize("seed", range(4))
def test_moves_complete_with_five_percent_of_statuses_lost(seed):
    reached, reason, dropped = move_on_a_lossy_bus(seed)
    assert reached, reason
    assert dropped > 5  # the losses happened


@pytest.mark.slow
def test_thirty_two_loss_patterns_all_complete():
    outcomes = [move_on_a_lossy_bus(seed) for seed in range(100, 132)]
    assert [reason for reached, reason, _ in outcomes if not reached] == []


def window_rates(q: np.ndarray, dt: float, w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Speed, acceleration and jerk of the sampled stream `q`, each over windows of `w`
    samples (finite differences `w` apart)."""
    span = w * dt
    v = (q[w:] - q[:-w]) / span
    a = (v[w:] - v[:-w]) / span
    return v, a, (a[w:] - a[:-w]) / span


def test_the_commanded_stream_keeps_speed_accel_and_jerk_limits(tmp_path):
    """Over the cycle log of moves with a planner detour: within max_speed and max_accel over
    every 50 ms window, within max_jerk over 100 ms windows, one tick of rounding allowed."""
    log = tmp_path / "move.jsonl"
    config = default_config()
    c = config.control
    with session(config, "sim", log_path=log) as ctl:
        for target in ((-0.1, 0.15), (0.15, -0.05), (0.0, 0.2)):
            ctl.move_to([Target(2, target)], c.tolerance, timeout_s=15)
    records = list(read_log(log))
    start = records[0]
    assert start["event"] == "start" and start["max_jerk"] == [c.max_jerk] * 3
    assert records[-1]["event"] == "stop" and records[-1]["reason"] == "done"
    assert any(r.get("event") == "plan" for r in records)  # a detour was planned and followed
    cycles = [r for r in records if "cycle" in r]
    assert not [r for r in cycles if "refused" in r]  # the guard never had to stop it dead
    q = np.array([r["command"] for r in cycles])
    dt = 1.0 / c.rate_hz
    tick = 2 * math.pi / 4096
    for w, limit, power in ((5, c.max_speed, 1), (5, c.max_accel, 2), (10, c.max_jerk, 3)):
        rates = window_rates(q, dt, w)[power - 1]
        # One tick of rounding in each sample the finite difference uses (1, 2, 4 of them,
        # up to 2**power ticks of error in the numerator).
        slack = (2 ** power) * tick / (w * dt) ** power
        assert np.max(np.abs(rates)) <= limit + slack, (w, power)


def test_a_target_only_the_config_limits_allow_is_blocked_by_the_calibration(tmp_path):
    """The calibrated range is narrower than the link limits: the move ends at once with
    "blocked by joint limits", instead of chasing the target until the timeout."""
    from armctl.hal import arm as arm_module

    config = default_config()
    narrow = arm_module.nominal_for(config)
    joints = tuple(replace(j, min_tick=j.zero_tick - 300, max_tick=j.zero_tick + 300)
                   for j in narrow.joints)
    calibration = Calibration(narrow.arm, joints)
    real = arm_module.calibration_for
    arm_module.calibration_for = lambda _config: calibration
    try:
        with session(config, "sim") as ctl:
            assert np.all(ctl.arm.upper < 0.5)  # the IK and the planner see the narrow range
            result = ctl.move_to([Target(2, (0.0, 0.2))], config.control.tolerance,
                                 timeout_s=30)
    finally:
        arm_module.calibration_for = real
    assert not result.reached
    assert result.reason.startswith("blocked by joint limits"), result.reason
    assert result.elapsed_s < 10  # of arm time: the stall and one plan, not the 30 s timeout


def test_the_teleop_stream_keeps_the_limits_too(tmp_path):
    """Random arrow keys, step changes and homing (a planned path) in a teleop session: the
    commanded stream over the cycle log keeps the same limits."""
    import random

    from armctl.control.teleop import Teleop

    log = tmp_path / "teleop.jsonl"
    config = default_config()
    c = config.control
    rng = random.Random(4)
    keys = ["up", "down", "left", "right", "w", "a", "s", "d", "+", "-", "h"]
    with session(config, "sim", log_path=log) as ctl:
        t = Teleop(ctl, config.home(), tolerance=c.tolerance)
        for k in range(1500):
            if k % 5 == 0:
                t.press(rng.choice(keys))
            t.tick()
    cycles = [r for r in read_log(log) if "cycle" in r]
    # A key changing the target while a planned path runs fast past a post can make the IK's
    # next step unsafe to stop from: the guard refuses it and brakes, within the limits below.
    assert_within_limits(np.array([r["command"] for r in cycles]), c)


def assert_within_limits(q: np.ndarray, c) -> None:
    """The commanded stream `q` (one row a cycle) within max_speed and max_accel over 50 ms
    windows and max_jerk over 100 ms windows, one tick of rounding allowed."""
    dt = 1.0 / c.rate_hz
    tick = 2 * math.pi / 4096
    for w, limit, power in ((5, c.max_speed, 1), (5, c.max_accel, 2), (10, c.max_jerk, 3)):
        rates = window_rates(q, dt, w)[power - 1]
        assert np.max(np.abs(rates)) <= limit + (2 ** power) * tick / (w * dt) ** power, power


@pytest.mark.parametrize("avoidance", ["none", "constraint"])
def test_keys_held_toward_a_post_stop_within_the_limits_outside_the_guard(tmp_path, avoidance):
    """The target driven hard at a post (the largest step, a key pressed every cycle, avoidance
    off or on): the arm stops short, braking within max_speed/max_accel/max_jerk, and neither
    the command nor the arm ever comes within 0.8 x margin of it."""
    from armctl.control.teleop import STEPS, Teleop
    from armctl.kinematics.fk import forward

    log = tmp_path / "held.jsonl"
    config = default_config()
    c = config.control
    with session(config, "sim", log_path=log) as ctl:
        ctl.move_to([Target(2, (0.08, 0.06))], c.tolerance)
        t = Teleop(ctl, config.home(), tolerance=c.tolerance)
        if avoidance == "none":
            t.press("o")
        t.state = replace(t.state, step_index=len(STEPS) - 1)
        clear, present = [], []
        for _ in range(150):
            t.press("right")  # at (0.16, 0.06): the first post, 25 mm radius
            cyc = t.tick()
            clear.append(ctl.last.clearance)
            present.append(ctl.last.present_clearance)
        tip = forward(ctl.arm, ctl.last.present).tips[-1]
    records = [r for r in read_log(log) if "cycle" in r]
    assert tip[0] < 0.16 - 0.025  # stopped short of the post, not past it
    assert min(clear) >= 0.8 * c.margin  # every command sent
    assert min(present) >= 0.8 * c.margin - 0.001  # the servos a tick or so behind
    assert_within_limits(np.array([r["command"] for r in records]), c)
    assert cyc.speed < 1e-3  # at rest at the end


def test_a_path_that_runs_into_a_post_is_braked_within_the_limits_outside_the_guard(tmp_path):
    """The last resort: a joint path straight through a post (a planner bug, a post that
    moved) followed at full speed. The guard refuses the step whose stopping point would cut
    past 0.8 x margin and brakes from the last accepted state: no command inside it, and no
    instant stop that breaks the acceleration limit."""
    from armctl.kinematics.solve import Problem, solve

    log = tmp_path / "through.jsonl"
    config = default_config()
    c = config.control
    with session(config, "sim", log_path=log) as ctl:
        ctl.move_to([Target(2, (0.08, 0.06))], c.tolerance)
        free = solve(Problem(ctl.arm, tuple(ctl.q_cmd.tolist()), (Target(2, (0.215, 0.06)),),
                             ctl.settings, (), "behind the post"))
        assert free.status == "reached"
        ctl.joint_path = [np.asarray(free.q)]
        cycles = [ctl.cycle() for _ in range(150)]
        refusals = ctl.refusals
    assert refusals > 0  # the guard had to act
    assert cycles[-1].speed < 1e-3  # and the arm came to rest short of the post
    assert min(cyc.clearance for cyc in cycles) >= 0.8 * c.margin
    assert min(cyc.present_clearance for cyc in cycles) >= 0.8 * c.margin - 0.001
    assert_within_limits(np.array([r["command"] for r in read_log(log) if "cycle" in r]), c)


def test_a_planned_detour_passes_its_waypoints_without_stopping():
    """Behind a post from home: the planner's path is followed without coming to rest at the
    waypoints whose turn the lookahead finds safe to cut (each turn checked ahead, the margin
    kept; one that is not is landed on), and the move takes about half the 9.1 s of arm time
    it took when the arm crept to rest before planning and stopped at every waypoint."""
    from armctl.control.move import REST_SPEED

    config = default_config()
    c = config.control
    with session(config, "sim") as ctl:
        rows: list[tuple[int, float]] = []
        result = ctl.move_to([Target(2, (-0.1, 0.15))], c.tolerance,
                             on_cycle=lambda cyc: rows.append((len(ctl.joint_path), cyc.speed)))
    assert result.reached, result.reason
    # on the way: while a waypoint other than the path's last is ahead (at the last one, the
    # goal, the arm comes to rest, and may do so before the finished path is cleared)
    following = [(waypoints, speed) for waypoints, speed in rows if waypoints > 1]
    assert len(following) > 100  # a detour was planned and followed
    turns = max(waypoints for waypoints, _ in following) - 1  # waypoints before the goal
    stops = {waypoints for waypoints, speed in following if speed <= REST_SPEED}
    assert turns >= 2 and len(stops) < turns  # most turns were cut without stopping
    assert result.min_clearance >= c.margin - 1e-5
    assert result.elapsed_s < 5.0  # simulated time: the same on any machine
