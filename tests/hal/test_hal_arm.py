"""JointArm against simulated servos through the real dynamixel_sdk: what a user of the arm sees."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from armctl.errors import CommError, ConfigError, HardwareError, SafetyStop
from armctl.hal.arm import JointArm, connect
from armctl.hal.calibration import Calibration, JointCalibration, save_calibration
from armctl.sim.faults import HW_OVERHEATING, HW_OVERLOAD, Faults

from .conftest import ARM


def servo(arm: JointArm, sid: int):
    return arm.port.chain.servo(sid)


def test_connect_starts_in_the_zero_pose_with_torque_off(arm: JointArm) -> None:
    np.testing.assert_allclose(arm.read_positions(), 0.0)
    assert not any(servo(arm, i).torque_enabled for i in arm.ids)
    assert arm.calibration.nominal


def test_enable_sets_goal_to_present_first_so_nothing_jumps(arm: JointArm) -> None:
    hand_moved = [2048 + 300, 2048 - 500, 2048 + 100]
    for sid, tick in zip(arm.ids, hand_moved, strict=True):
        servo(arm, sid).set_present_ticks(tick)
        servo(arm, sid).set_value("Goal Position", 2048)  # a stale goal from an earlier run
    held = arm.enable()
    assert all(servo(arm, i).torque_enabled for i in arm.ids)
    assert [servo(arm, i).goal_ticks for i in arm.ids] == hand_moved
    arm.clock.sleep(1.0)
    assert [servo(arm, i).present_ticks for i in arm.ids] == hand_moved
    np.testing.assert_allclose(arm.read_positions(), held)


def test_enable_writes_calibrated_limits_to_eeprom_as_a_second_guard(arm: JointArm) -> None:
    arm.enable()
    for j in arm.calibration.joints:
        s = servo(arm, j.id)
        assert (s.value("Min Position Limit"), s.value("Max Position Limit")) == \
            (j.min_tick, j.max_tick)
        assert s.value("Return Delay Time") == 0
    goal = arm.models[1].item("Goal Position")
    with pytest.raises(HardwareError, match="servo ID 1 .*refused.*limit"):
        arm.bus.write(1, goal, arm.calibration.joints[0].max_tick + 50)


def test_enable_refuses_torque_when_a_joint_is_outside_its_range(arm: JointArm) -> None:
    servo(arm, 2).set_present_ticks(2048 + int(2.5 / arm.models[2].rad_per_tick))
    with pytest.raises(SafetyStop, match=r"joint 'fore' \(ID 2\) is at tick \d+ \(\+2\.(49|50)"):
        arm.enable()
    assert not any(servo(arm, i).torque_enabled for i in arm.ids)


@pytest.mark.parametrize(("fast", "statuses", "per_cycle"), [(True, 1, 78), (False, 3, 91)])
def test_one_sync_write_and_one_sync_read_per_cycle(config_factory, fast, statuses,
                                                    per_cycle) -> None:
    # FAST SYNC READ by default (one status for the three servos), the plain one when the
    # config turns it off (a status per servo)
    config = config_factory(bus={**ARM["bus"], "fast_sync_read": fast})
    arm = connect(config, quiet=True)
    try:
        assert arm.fast_read is fast
        arm.enable()
        counters = arm.port.counters
        counters.reset()
        cycles = 50
        for k in range(cycles):
            arm.read_positions()
            arm.write_goals(np.full(3, 0.01 * k))
            arm.clock.sleep(0.01)
        assert counters.tx_packets == 2 * cycles
        assert counters.rx_packets == statuses * cycles  # for the sync read only
        assert (counters.tx_bytes + counters.rx_bytes) / cycles == per_cycle
    finally:
        arm.close(on_exit="torque_off")


@pytest.mark.parametrize("answer", ["instruction error", "silence"])
def test_servos_without_fast_sync_read_keep_the_plain_one(config_factory, answer) -> None:
    # firmware older than FAST SYNC READ answers it with an instruction error from each servo,
    # or not at all: the probe says no, waits out the statuses, and the reads stay plain and
    # right (no stray status read as the next exchange's)
    config = config_factory(bus={**ARM["bus"], "fast_sync_read": False})
    arm = connect(config, quiet=True)
    try:
        clean = arm.read_positions()
        chain = arm.port.chain
        handle = chain.handle

        def old_firmware(data: bytes, baudrate: int | None = None):
            if data[7] != 0x8A:  # FAST SYNC READ
                return handle(data, baudrate)
            if answer == "silence":
                return []
            return [chain.reply(s, 2) for s in chain.servos]  # 2: instruction error

        chain.handle = old_firmware
        assert not arm.use_fast_read()
        assert not arm.fast_read
        arm.clock.sleep(0.01)
        assert arm.port.getBytesAvailable() == 0  # no status of the probe comes in later
        for _ in range(3):
            np.testing.assert_array_equal(arm.read_positions(), clean)
    finally:
        arm.close(on_exit="torque_off")


def test_goals_are_followed(arm: JointArm) -> None:
    arm.enable()
    target = np.array([0.6, -0.4, 0.3])
    sent = arm.write_goals(target)
    np.testing.assert_allclose(sent, target, atol=arm.models[1].rad_per_tick)
    arm.clock.sleep(2.0)
    np.testing.assert_allclose(arm.read_positions(), sent, atol=1e-9)


def test_out_of_range_goals_are_clamped_and_reported(arm: JointArm) -> None:
    arm.enable()
    sent = arm.write_goals([5.0, -math.inf, 0.0])
    np.testing.assert_allclose(sent[:2], [arm.upper[0], arm.lower[1]])
    assert servo(arm, 1).goal_ticks == arm.calibration.joints[0].max_tick


def test_nan_goal_writes_nothing(arm: JointArm) -> None:
    arm.enable()
    before = arm.port.counters.tx_packets
    with pytest.raises(SafetyStop, match="joint 'hand'.*NaN"):
        arm.write_goals([0.1, 0.1, float("nan")])
    assert arm.port.counters.tx_packets == before


@settings(max_examples=60, suppress_health_check=[HealthCheck.function_scoped_fixture],
          deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=3, max_size=3))
def test_no_goal_ever_reaches_a_servo_outside_the_calibrated_range(arm: JointArm, q) -> None:
    before = [servo(arm, j.id).goal_ticks for j in arm.calibration.joints]
    if any(math.isnan(x) for x in q):
        with pytest.raises(SafetyStop):
            arm.write_goals(q)
        assert [servo(arm, j.id).goal_ticks for j in arm.calibration.joints] == before
        return
    arm.write_goals(q)
    for j in arm.calibration.joints:
        assert j.min_tick <= servo(arm, j.id).goal_ticks <= j.max_tick


def test_one_arm_may_mix_models_that_share_the_register_layout(config_factory) -> None:
    config = config_factory(servos=[{"id": 1, "model": "XM430-W350"},
                                    {"id": 2, "model": "XL430-W250"},
                                    {"id": 3, "model": "XL330-M288"}])
    arm = connect(config, quiet=True)
    try:
        arm.enable()
        sent = arm.write_goals([0.2, -0.2, 0.1])
        arm.clock.sleep(1.0)
        np.testing.assert_allclose(arm.read_positions(), sent, atol=1e-9)
        assert arm.status()[2].current_ma is not None and arm.status()[1].load_percent is not None
    finally:
        arm.close(on_exit="torque_off")


def test_models_with_different_layouts_cannot_share_a_sync_read(config_factory) -> None:
    config = config_factory(servos=[{"id": 1, "model": "XL430-W250"},
                                    {"id": 2, "model": "PH42-020-S300"},
                                    {"id": 3, "model": "XL430-W250"}])
    with pytest.raises(ConfigError, match="'Present Position' sits at different addresses"):
        connect(config, quiet=True)


def test_hardware_error_stops_the_cycle_with_its_names(arm: JointArm) -> None:
    arm.enable()
    servo(arm, 2).raise_hardware_error(HW_OVERLOAD | HW_OVERHEATING)
    with pytest.raises(HardwareError) as info:
        arm.read_positions()
    message = str(info.value)
    assert "servo ID 2 (joint 'fore')" in message
    assert "overheating" in message and "overload" in message and "\n" not in message
    status = {s.id: s for s in arm.status()}
    assert status[2].hardware_errors == ("overheating", "overload")
    assert not status[2].torque_on and status[1].torque_on


def test_reboot_clears_the_hardware_error(arm: JointArm) -> None:
    arm.enable()
    servo(arm, 3).raise_hardware_error(HW_OVERLOAD)
    arm.reboot(3)
    assert {s.id: s.hardware_errors for s in arm.status()}[3] == ()
    arm.read_positions()  # no alert any more
    arm.enable()
    assert servo(arm, 3).torque_enabled


def test_status_reports_health(arm: JointArm) -> None:
    arm.enable()
    arm.write_goals([1.0, 0.0, 0.0])
    arm.clock.sleep(0.05)
    first = arm.status()[0]
    assert first.id == 1 and first.link == "upper" and first.moving and first.torque_on
    assert 10 < first.voltage_v < 13 and 20 <= first.temperature_c < 80
    assert first.load_percent is not None and first.current_ma is None


def test_long_move_completes_under_five_percent_dropped_status(arm: JointArm) -> None:
    arm.port.chain.set_faults(Faults(drop_status=0.05, seed=7))
    arm.enable()
    start = arm.read_positions()
    goal = np.array([1.2, -1.0, 0.8])
    for k in range(1, 301):  # 3 s at 100 Hz, a straight joint-space ramp
        arm.read_positions()
        arm.write_goals(start + (goal - start) * min(1.0, k / 200))
        arm.clock.sleep(0.01)
    np.testing.assert_allclose(arm.read_positions(), goal, atol=2 * arm.models[1].rad_per_tick)
    assert arm.bus.retried > 10  # drops happened and were recovered
    assert arm.port.chain.stats.dropped_status > 10


def test_a_lost_status_is_read_again_from_that_servo_alone(config_factory) -> None:
    """One status lost in a sync read: the servos before it are kept, it and the ones after it
    are read one by one; the reading is the same as without the loss."""
    arm = connect(config_factory(bus={**ARM["bus"], "fast_sync_read": False}), quiet=True)
    try:
        reread, statuses = _reread_after_losing(
            arm, lambda replies: [r for r in replies if r.servo_id != 2])
    finally:
        arm.close(on_exit="torque_off")
    assert (reread, statuses) == (2, 3)  # servos 2 and 3 re-read, servo 1 kept


def test_a_lost_fast_status_is_read_again_servo_by_servo(arm: JointArm) -> None:
    """The fast read's one status lost: each servo is read on its own, the reading the same."""
    assert arm.fast_read
    assert _reread_after_losing(arm, lambda replies: []) == (3, 1)  # one status held all three


def test_a_fast_read_that_keeps_failing_gives_way_to_the_plain_one(arm: JointArm,
                                                                   caplog) -> None:
    # every servo answers on its own, but their shared fast status never arrives (a bus that
    # cannot carry the servos' hand-over mid-packet): after five in a row the reader keeps to
    # the plain sync read; four in a row, then one that arrives, do not make it give up
    from armctl.hal.bus import FAST_GIVE_UP

    arm.enable()
    clean = arm.read_positions()
    chain = arm.port.chain
    handle = chain.handle
    lose = [True] * (FAST_GIVE_UP - 1) + [False] + [True] * FAST_GIVE_UP

    def flaky(data: bytes, baudrate: int | None = None):
        replies = handle(data, baudrate)
        if data[7] == 0x8A and lose:  # FAST SYNC READ
            return [] if lose.pop(0) else replies
        return replies

    chain.handle = flaky
    try:
        for _ in range(FAST_GIVE_UP):
            np.testing.assert_array_equal(arm.read_positions(), clean)
        assert arm.fast_read  # the fifth arrived: the run of losses was broken
        for _ in range(FAST_GIVE_UP):
            np.testing.assert_array_equal(arm.read_positions(), clean)
        assert not arm.fast_read
        counters = arm.port.counters
        counters.reset()
        np.testing.assert_array_equal(arm.read_positions(), clean)
        assert counters.rx_packets == 3  # a status per servo now
    finally:
        chain.handle = handle
    assert "plain sync read from now on" in caplog.text


def _reread_after_losing(arm: JointArm, lose) -> tuple[int, int]:
    """Read the positions with ``lose`` applied to the first exchange's statuses; the reading
    must be the one without the loss. Returns the servos read again and the statuses lost from.
    """
    arm.enable()
    clean = arm.read_positions()
    chain = arm.port.chain
    handle = chain.handle
    statuses: list[int] = []

    def losing(data: bytes, baudrate: int | None = None):
        replies = handle(data, baudrate)
        if not statuses:
            statuses.append(len(replies))
            return lose(replies)
        return replies

    chain.handle = losing
    try:
        before = arm.bus.retried
        np.testing.assert_array_equal(arm.read_positions(), clean)
    finally:
        chain.handle = handle
    return arm.bus.retried - before, statuses[0]


def test_unplugged_servo_raises_comm_error_naming_it(arm: JointArm) -> None:
    arm.enable()
    arm.port.chain.set_faults(Faults(unplugged=frozenset({3})))
    t0 = arm.clock.now()
    with pytest.raises(CommError, match=r"servo ID 3 \(joint 'hand'\) did not answer .* 4 tries"):
        arm.read_positions()
    # The sync read, then 4 tries of that servo alone, each waiting the configured timeout:
    # 2 x 1 ms latency + 2 ms slack + wire time
    assert arm.clock.now() - t0 < 5 * 0.0045


def test_unplugged_bus_raises_comm_error(arm: JointArm) -> None:
    arm.port.chain.set_faults(Faults(bus_unplugged=True))
    with pytest.raises(CommError, match="servo ID 1"):
        arm.read_positions()


def test_connect_to_a_missing_servo_names_it(config) -> None:
    from armctl.hal import arm as arm_module

    real_open = arm_module.open_locked

    def open_without_3(*args, **kwargs):
        kwargs["servos"] = kwargs["servos"][:2]
        kwargs["positions"] = kwargs["positions"][:2]
        return real_open(*args, **kwargs)

    arm_module.open_locked = open_without_3
    try:
        with pytest.raises(CommError, match=r"servo ID 3 \(joint 'hand'\)"):
            connect(config, quiet=True)
    finally:
        arm_module.open_locked = real_open


def test_watchdog_stops_servos_when_the_host_goes_quiet(arm: JointArm) -> None:
    arm.enable()
    arm.arm_watchdog(0.1)
    for k in range(20):  # a running loop keeps it fed
        arm.read_positions()
        arm.write_goals([0.02 * k, 0.0, 0.0])
        arm.clock.sleep(0.01)
    assert arm.watchdog_tripped() == ()
    arm.write_goals([1.5, 0.0, 0.0])
    arm.clock.sleep(0.3)  # the host dies
    assert arm.watchdog_tripped() == (1, 2, 3)
    stopped = servo(arm, 1).present_ticks
    arm.clock.sleep(1.0)
    assert servo(arm, 1).present_ticks == stopped < arm.ticks([1.5, 0.0, 0.0])[0]
    arm.arm_watchdog(0.1)  # re-arming clears the trip
    assert arm.watchdog_tripped() == ()


def test_close_hold_keeps_torque_and_disarms_the_watchdog(config) -> None:
    arm = connect(config, quiet=True)
    arm.enable()
    arm.arm_watchdog(0.1)
    chain = arm.port.chain
    arm.close(on_exit="hold")
    chain.clock.sleep(1.0)
    assert all(chain.servo(i).torque_enabled and not chain.servo(i).watchdog_tripped
               for i in (1, 2, 3))


def test_close_torque_off(config) -> None:
    arm = connect(config, quiet=True)
    arm.enable()
    chain = arm.port.chain
    arm.close(on_exit="torque_off")
    assert not any(chain.servo(i).torque_enabled for i in (1, 2, 3))
    arm.close()  # twice is fine


def test_calibration_file_is_checked_against_the_servos(tmp_path: Path, config_factory) -> None:
    from armctl.servo_models import model_by_name

    xl330 = model_by_name("XL330-M288")
    joints = tuple(JointCalibration(n, i, xl330, 2048, 1, 1000, 3000)
                   for n, i in (("upper", 1), ("fore", 2), ("hand", 3)))
    save_calibration(Calibration("hal3", joints), tmp_path / "c.yaml")
    config = config_factory(calibration="c.yaml")
    with pytest.raises(ConfigError, match="calibrated for XL330-M288 but the servo reports "
                                          "XL430-W250"):
        connect(config, quiet=True)


def test_calibrated_direction_and_zero_map_to_ticks(tmp_path: Path, config_factory) -> None:
    from armctl.servo_models import model_by_name

    xl430 = model_by_name("XL430-W250")
    joints = (JointCalibration("upper", 1, xl430, 2100, 1, 500, 3600),
              JointCalibration("fore", 2, xl430, 2000, -1, 500, 3600),
              JointCalibration("hand", 3, xl430, 2048, 1, 1100, 3000))
    save_calibration(Calibration("hal3", joints), tmp_path / "c.yaml")
    arm = connect(config_factory(calibration="c.yaml"), quiet=True)
    try:
        np.testing.assert_allclose(arm.read_positions(), 0.0)  # the sim starts at the zero pose
        arm.enable()
        arm.write_goals([0.5, 0.5, 0.0])
        arm.clock.sleep(1.0)
        step = xl430.rad_per_tick
        assert servo(arm, 1).present_ticks == 2100 + round(0.5 / step)
        assert servo(arm, 2).present_ticks == 2000 - round(0.5 / step)
    finally:
        arm.close(on_exit="torque_off")


def test_nominal_calibration_is_announced(config, caplog) -> None:
    connect(config).close()
    assert "nominal calibration" in caplog.text


def test_enable_after_a_tripped_watchdog_clears_it_and_follows_goals_again(arm: JointArm) -> None:
    arm.enable()
    arm.arm_watchdog(0.05)
    arm.clock.sleep(0.2)  # the previous run died
    assert arm.watchdog_tripped() == (1, 2, 3)
    arm.enable()
    assert arm.watchdog_tripped() == ()
    sent = arm.write_goals([0.3, 0.0, 0.0])
    arm.clock.sleep(1.0)
    np.testing.assert_allclose(arm.read_positions(), sent, atol=1e-9)


def test_a_configured_arm_needs_no_eeprom_writes_the_second_time(arm: JointArm) -> None:
    assert arm.eeprom_changes()  # fresh servos: factory limits, 250 us return delay
    arm.enable()
    assert arm.eeprom_changes() == []
    arm.enable()  # holding already: stays on, nothing rewritten
    assert all(servo(arm, i).torque_enabled for i in arm.ids)


def test_a_model_without_a_bus_watchdog_is_refused_before_the_port_opens(config_factory) -> None:
    config = config_factory(servos=[{"id": 1, "model": "XL320"}, {"id": 2, "model": "XL320"},
                                    {"id": 3, "model": "XL320"}])
    with pytest.raises(ConfigError, match="XL320 has no 'Bus Watchdog' register"):
        connect(config, quiet=True)


@pytest.mark.parametrize(("speed", "accel", "expected"), [
    (1.5, 8.0, (63, 22)),  # ceil(1.5 / 0.02397), ceil(8.0 / 0.3745)
    (1e3, 1e9, (32767, 32767)),  # beyond the registers' range: the servo's own maximum
    (0.0, 0.0, (1, 1)),  # 0 would mean "no limit" to the servo
])
def test_profile_is_rounded_up_and_kept_inside_the_registers(arm: JointArm, speed, accel,
                                                             expected) -> None:
    arm.set_profile(speed, accel)
    for j in arm.calibration.joints:
        got = (servo(arm, j.id).value("Profile Velocity"),
               servo(arm, j.id).value("Profile Acceleration"))
        assert got == expected


def test_the_hal_and_the_simulator_import_no_kinematics_and_no_config() -> None:
    """docs/architecture.md: the HAL knows nothing of IK, the simulator nothing of either."""
    code = ("import sys, armctl.hal.arm, armctl.hal.calibrate, armctl.sim.chain; "
            "print(sorted(m for m in sys.modules if m.startswith(('armctl.kinematics', "
            "'armctl.config', 'armctl.control'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_status_is_one_read_per_servo_and_decodes_every_field(arm: JointArm) -> None:
    arm.enable()
    servo(arm, 2).set_temperature(47)
    servo(arm, 3).set_supply_voltage(11.8)
    arm.port.counters.reset()
    status = {s.id: s for s in arm.status()}
    assert arm.port.counters.tx_packets == arm.n  # not one per register (6 a servo)
    assert status[2].temperature_c == 47 and status[3].voltage_v == pytest.approx(11.8)
    assert all(s.torque_on and s.hardware_errors == () for s in status.values())
    assert all(s.load_percent is not None and s.current_ma is None for s in status.values())
