"""The controller on the simulated servos, through the HAL and dynamixel-sdk's packets.

Simulated time: a ten-second move runs in milliseconds, and the tests assert what a user sees
(where the tip ends, what is on the wire, what the log holds, how the arm is left), never speed.
"""

from __future__ import annotations

import math
import traceback
from dataclasses import replace

import numpy as np
import pytest

from armctl.config import default_config
from armctl.control.log import read_log
from armctl.control.session import session
from armctl.errors import CommError, HardwareError, SafetyStop
from armctl.kinematics.fk import forward
from armctl.kinematics.targets import Target
from armctl.sim.faults import HW_OVERHEATING, Faults

TIP = 2


@pytest.fixture
def config():
    return default_config()


def no_obstacles(config):
    return replace(config, obstacles=())


def chain_of(ctl):
    return ctl.joints.port.chain


def test_move_reaches_target_one_sync_read_and_write_a_cycle(config, tmp_path):
    log = tmp_path / "move.jsonl"
    with session(no_obstacles(config), "sim", log_path=log) as ctl:
        port = ctl.joints.port
        ctl.start()
        port.counters.reset()
        result = ctl.move_to([Target(TIP, (0.10, 0.15))], config.control.tolerance)
        tx = port.counters.tx_packets
        stats = ctl.stats()
    assert result.reached, result.reason
    assert result.error <= config.control.tolerance
    assert math.dist(result.tip, (0.10, 0.15)) <= config.control.tolerance
    # One GroupSyncRead instruction and one GroupSyncWrite instruction per cycle, nothing else.
    assert tx == 2 * result.cycles
    assert stats.rate_hz == pytest.approx(config.control.rate_hz, rel=1e-6)
    assert (stats.overruns, stats.bus_bound) == (0, 0)
    records = [r for r in read_log(log) if "cycle" in r]
    assert len(records) == result.cycles
    last = records[-1]
    assert set(last) >= {"t", "target", "present", "command", "present_ticks", "command_ticks",
                         "clearance", "error"}
    assert last["target"] == [[0.10, 0.15, None]]


def test_the_log_holds_the_ticks_read_and_sent_not_angles_converted_back(config, tmp_path):
    log = tmp_path / "ticks.jsonl"
    with session(no_obstacles(config), "sim", log_path=log) as ctl:
        ctl.cycle()
        joint = ctl.joints.calibration.joints[1]
        chain_of(ctl).servo(joint.id).set_present_ticks(joint.max_tick + 15)  # within the slack
        ctl.cycle()
        sent = [s.goal_ticks for s in chain_of(ctl).servos]
    last = [r for r in read_log(log) if "cycle" in r][-1]
    assert last["present_ticks"][1] == joint.max_tick + 15  # not clamped to max_tick
    assert last["command_ticks"] == sent


def test_ten_second_move_in_simulated_time(config):
    slow = replace(config, control=replace(config.control, max_speed=0.2, max_accel=1.0))
    with session(no_obstacles(slow), "sim") as ctl:
        result = ctl.move_to([Target(TIP, (-0.05, 0.20))], slow.control.tolerance,
                             timeout_s=60)
    assert result.reached, result.reason
    assert result.elapsed_s > 10.0
    assert result.cycles == pytest.approx(result.elapsed_s * 100, abs=2)


def test_commanded_speed_and_limits_hold_on_every_cycle(config):
    limits_hit = []
    c = config.control
    with session(no_obstacles(config), "sim") as ctl:
        lower, upper = ctl.lower, ctl.upper
        prev = [None]

        cal = ctl.joints.calibration.joints
        lo_ticks = np.array([j.min_tick for j in cal])
        hi_ticks = np.array([j.max_tick for j in cal])

        def check(cyc):
            q = cyc.command
            sent = ctl.joints.last_goal_ticks
            limits_hit.append(bool(np.all(sent >= lo_ticks) and np.all(sent <= hi_ticks)))
            # Radians within half a tick of the limits (the tick grid does not hit 2.6 rad).
            assert np.all(q >= lower - 1e-3) and np.all(q <= upper + 1e-3)
            if prev[0] is not None:
                # One tick of quantisation (0.0015 rad) on top of the speed limit.
                assert np.max(np.abs(q - prev[0])) <= c.max_speed / c.rate_hz + 0.002
            prev[0] = q

        ctl.move_to([Target(TIP, (-0.2, -0.1))], c.tolerance, on_cycle=check)
        ctl.move_to([Target(TIP, (0.5, 0.5))], c.tolerance, on_cycle=check)  # out of reach
    assert limits_hit and all(limits_hit)


def test_target_change_mid_move_takes_effect_next_cycle(config):
    cfg = no_obstacles(config)
    new = (-0.1, 0.2)

    def tip_of(q):
        return forward(cfg.arm, q).tips[TIP]

    def next_cycle(change: bool):
        # The simulated session is deterministic: the same cycles give the same commands.
        with session(cfg, "sim") as ctl:
            ctl.set_tip_target(0.15, -0.1)
            for _ in range(20):
                ctl.cycle()
            if change:
                ctl.set_tip_target(*new)
            cyc = ctl.cycle()
            command = ctl.q_cmd.copy()
            if change:  # nothing but cycling from here: no move_to re-setting the target
                for _ in range(3000):
                    if ctl.settled(cfg.control.tolerance):
                        break
                    ctl.cycle()
                assert ctl.settled(cfg.control.tolerance)
                assert math.dist(tip_of(ctl.last.present), new) <= cfg.control.tolerance
            return cyc, command

    (_, kept_q), (changed, changed_q) = next_cycle(False), next_cycle(True)
    # The very next command already heads for the new target instead of the old one. Jerk-
    # limited, it turns by well under a tick in one cycle: compare the continuous command.
    assert not np.array_equal(changed_q, kept_q)
    assert math.dist(tip_of(changed_q), new) < math.dist(tip_of(kept_q), new)
    assert changed.error == pytest.approx(math.dist(changed.tip, new), abs=1e-12)


def test_unreachable_target_is_an_outcome_with_a_reason(config):
    with session(no_obstacles(config), "sim") as ctl:
        result = ctl.move_to([Target(TIP, (0.40, 0.0))], config.control.tolerance)
    assert not result.reached
    assert result.reason.startswith("out of reach")
    # Stretched toward it: the tip is at the edge of the reach, on the line to the target.
    assert result.error == pytest.approx(0.40 - config.arm.reach, abs=2e-3)


def test_obstacles_keep_their_clearance_on_every_cycle(config):
    clearances = []
    with session(config, "sim") as ctl:
        for p in [(0.10, 0.18), (0.20, -0.05), (-0.15, 0.0)]:
            ctl.move_to([Target(TIP, p)], config.control.tolerance, timeout_s=10,
                        on_cycle=lambda c: clearances.append(c.clearance))
    assert min(clearances) >= config.control.margin * 0.5
    assert min(clearances) > 0


def test_target_inside_an_obstacle_is_refused(config):
    inside = config.obstacles[0].center
    with session(config, "sim") as ctl, pytest.raises(SafetyStop, match="refused"):
        ctl.move_to([Target(TIP, inside)], config.control.tolerance)


def test_hardware_error_stops_and_the_arm_holds(config):
    with pytest.raises(HardwareError) as err, session(no_obstacles(config), "sim") as ctl:
        chain = chain_of(ctl)
        ctl.set_tip_target(0.0, 0.2)
        for _ in range(30):
            ctl.cycle()
        chain.set_faults(Faults(hardware_errors={2: HW_OVERHEATING}))
        for _ in range(30):
            ctl.cycle()
    assert "overheating" in str(err.value) and "joint 'fore'" in str(err.value)
    assert "\n" not in str(err.value)


def test_a_fault_ends_the_goal_writes_within_100_ms_and_the_run_within_1_s(config, tmp_path):
    import time

    log = tmp_path / "fault.jsonl"
    with pytest.raises(HardwareError), session(no_obstacles(config), "sim", log_path=log) as ctl:
        ctl.set_tip_target(0.0, 0.2)
        for _ in range(20):
            ctl.cycle()
        t_fault, wall = ctl.clock.now(), time.perf_counter()
        chain_of(ctl).set_faults(Faults(hardware_errors={2: HW_OVERHEATING}))
        for _ in range(100):
            ctl.cycle()
    wall = time.perf_counter() - wall
    records = list(read_log(log))
    last_goal = [r for r in records if "cycle" in r][-1]["t"]  # the cycle's write ends it
    assert last_goal - t_fault <= 0.1
    assert records[-1]["event"] == "stop" and "overheating" in records[-1]["reason"]
    assert records[-1]["t"] - t_fault <= 1.0 and wall <= 1.0


@pytest.mark.parametrize("on_exit", ["hold", "torque_off"])
def test_hardware_error_is_reported_once_and_the_healthy_servos_are_settled(config, on_exit,
                                                                            capsys):
    cfg = replace(no_obstacles(config), control=replace(config.control, on_exit=on_exit))
    with pytest.raises(HardwareError, match="overheating"), session(cfg, "sim") as ctl:
        chain = chain_of(ctl)
        ctl.set_tip_target(0.0, 0.2)
        for _ in range(5):
            ctl.cycle()
        chain.set_faults(Faults(hardware_errors={2: HW_OVERHEATING}))
        for _ in range(30):
            ctl.cycle()
    # The caller prints the error; closing the arm adds no second copy of it.
    assert capsys.readouterr().err == ""
    # Servo 2 in alarm does not keep servo 3 (after it on the bus) armed or holding.
    healthy = [chain.servo(1), chain.servo(3)]
    assert all(s.value("Bus Watchdog") == 0 for s in healthy)
    assert all(s.torque_enabled == (on_exit == "hold") for s in healthy)


def test_unplugged_bus_is_a_comm_error_and_the_exit_still_runs(config):
    with pytest.raises(CommError) as err, session(no_obstacles(config), "sim") as ctl:
        ctl.set_tip_target(0.0, 0.2)
        ctl.cycle()
        chain_of(ctl).set_faults(Faults(bus_unplugged=True))
        for _ in range(10):
            ctl.cycle()
    # The error is the cycle's own: the exit ran after it on the dead bus without raising one of
    # its own in its place (which would be a CommError too).
    frames = [f.f_code.co_name for f, _ in traceback.walk_tb(err.value.__traceback__)]
    assert "cycle" in frames and "settle_arm" not in frames


def test_joint_pushed_out_of_range_stops_motion(config):
    with pytest.raises(SafetyStop, match="joint 'fore'.*left its calibrated range"), \
            session(no_obstacles(config), "sim") as ctl:
        ctl.cycle()
        servo = chain_of(ctl).servo(2)
        servo.set_present_ticks(4000)  # ~172°, past the 2.6 rad limit
        ctl.cycle()


@pytest.mark.parametrize("on_exit", ["hold", "torque_off"])
def test_exception_leaves_the_arm_in_on_exit_state(config, on_exit):
    cfg = replace(no_obstacles(config), control=replace(config.control, on_exit=on_exit))
    seen = {}
    with pytest.raises(RuntimeError, match="a bug in a script"), session(cfg, "sim") as ctl:
        seen["chain"] = chain_of(ctl)
        ctl.set_tip_target(0.0, 0.2)
        for _ in range(40):
            ctl.cycle()
        raise RuntimeError("a bug in a script")
    servos = seen["chain"].servos
    if on_exit == "torque_off":
        assert not any(s.torque_enabled for s in servos)
    else:
        assert all(s.torque_enabled for s in servos)
        # Holding where it was: the goal is the present position, not the old target.
        assert all(abs(s.goal_ticks - s.present_ticks) <= 2 for s in servos)
    assert all(s.value("Bus Watchdog") == 0 for s in servos)


def test_watchdog_is_armed_while_running(config):
    with session(no_obstacles(config), "sim") as ctl:
        ctl.cycle()
        assert all(s.value("Bus Watchdog") > 0 for s in chain_of(ctl).servos)


def test_hold_target_keeps_a_tip_still(config):
    with session(no_obstacles(config), "sim") as ctl:
        ctl.move_to([Target(TIP, (0.15, 0.10))], config.control.tolerance)
        elbow = forward(config.arm, ctl.last.present).tips[1].copy()
        hand = config.arm.lengths[TIP]
        tip = (float(elbow[0] + hand * math.cos(1.0)), float(elbow[1] + hand * math.sin(1.0)))
        result = ctl.move_to([Target(1, None), Target(TIP, tip)], config.control.tolerance,
                             timeout_s=10)
        moved = np.linalg.norm(forward(config.arm, ctl.last.present).tips[1] - elbow)
    assert result.reached, result.reason
    assert moved < 2e-3


def test_guard_stops_short_of_an_obstacle_even_without_avoidance(config, tmp_path):
    log = tmp_path / "guard.jsonl"
    cfg = replace(config, control=replace(config.control, avoidance="none"))
    clearances = []
    with session(cfg, "sim", log_path=log) as ctl:
        ctl.move_to([Target(TIP, (0.05, 0.15))], cfg.control.tolerance)
        # Straight through the first post (centre (0.16, 0.06)) to a free point behind it.
        result = ctl.move_to([Target(TIP, (0.21, 0.07))], cfg.control.tolerance, timeout_s=5,
                             on_cycle=lambda c: clearances.append(c.present_clearance))
    assert not result.reached
    assert "obstacle" in result.reason
    # The loop brakes (within its limits) before the command, or where it would come to rest,
    # goes inside the margin; the guard's refusal at 0.8 x margin is the last resort.
    assert min(clearances) > 0.8 * cfg.control.margin - 0.002  # the servos' lag behind it
    commands = [r["command"] for r in read_log(log) if "cycle" in r]
    assert len(commands) > 10


def test_out_of_reach_behind_an_obstacle_ends_at_the_closest_reachable_pose(config):
    # From home the folded arm comes to rest against the post at (0.16, 0.06) when stretching
    # toward (0.5, 0.5); the planner takes it around to the pose stretched toward the target.
    with session(config, "sim") as ctl:
        result = ctl.move_to([Target(TIP, (0.5, 0.5))], config.control.tolerance)
        clearance = ctl.last.clearance
    assert not result.reached
    assert result.reason.startswith("out of reach")
    assert "stretched toward it" in result.reason
    assert result.error == pytest.approx(math.hypot(0.5, 0.5) - config.arm.reach, abs=2e-3)
    assert clearance >= config.control.margin * 0.8


@pytest.mark.parametrize(("rate_hz", "bus_bound"), [(1000.0, 0), (2000.0, 50)])
def test_a_rate_the_bus_cannot_carry_is_bus_bound_not_overrun(config, rate_hz, bus_bound):
    # the in-process port paced at 1 Mbaud, the plain sync read: a cycle's 91 bytes take 910 µs
    # of the arm's time, so 1 kHz fits and 2 kHz ends every cycle late, each only by its wait
    # for the bus
    fast = replace(no_obstacles(config), control=replace(config.control, rate_hz=rate_hz),
                   bus=replace(config.bus, baudrate=1_000_000, fast_sync_read=False))
    with session(fast, "sim") as ctl:
        ctl.joints.port.pace = True
        ctl.start()
        ctl.run(50)
        stats = ctl.stats()
        waited = ctl.last.timing.bus_wait_s
    assert (stats.cycles, stats.bus_bound, stats.overruns) == (50, bus_bound, 0)
    assert waited == pytest.approx(91 * 10 / 1_000_000)
    assert stats.rate_hz == pytest.approx(min(rate_hz, 1_000_000 / 910))  # the bus's rate


@pytest.mark.parametrize(("compute_s", "bus_s", "overruns"), [(300e-6, 910e-6, 0),
                                                            (600e-6, 460e-6, 50)])
def test_work_hidden_behind_the_statuses_is_the_bus_s_time_not_the_host_s(config, compute_s,
                                                                          bus_s, overruns):
    # 1 Mbaud, paced, the plain sync read: its instruction takes 170 µs, its statuses 450 µs,
    # the sync write 290 µs. An IK of 300 µs runs while the statuses travel: the cycle lasts as
    # long as with none, all of it the bus's, and 2 kHz (500 µs) is bus-bound. One of 600 µs
    # outlasts them: the statuses wait for the host, 150 µs of the cycle are the host's, and
    # an IK that slow makes every cycle an overrun.
    from armctl.control.loop import Controller, make_solver
    from armctl.hal.arm import connect

    arm_config = replace(no_obstacles(config), bus=replace(config.bus, baudrate=1_000_000,
                                                           fast_sync_read=False))
    joints = connect(arm_config, "sim", quiet=True)
    joints.port.pace = True
    solve = make_solver(arm_config.arm, (), arm_config.control.solver_settings())

    def slow_solve(q, targets):
        joints.clock.sleep(compute_s)
        return solve(q, targets)

    ctl = Controller(joints, arm_config.arm, (), arm_config.control.solver_settings(),
                     rate_hz=2000.0, solver=slow_solve, watchdog_s=None)
    try:
        ctl.enable_torque()
        ctl.set_tip_target(0.05, 0.2)
        ctl.run(50)
        stats = ctl.stats()
        timing = ctl.last.timing
    finally:
        ctl.close()
        joints.close(on_exit="torque_off")
    assert timing.bus_wait_s == pytest.approx(bus_s)
    assert (stats.cycles, stats.overruns, stats.bus_bound) == (50, overruns, 50 - overruns)
    assert stats.rate_hz == pytest.approx(1 / (910e-6 + max(0.0, compute_s - 450e-6)))
