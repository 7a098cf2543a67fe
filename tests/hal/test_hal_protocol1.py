"""The HAL on Protocol 1.0 servos (AX-12A, MX-28 in Protocol 1.0), through the real SDK against
the simulated servos: the same guarantees as the Protocol 2.0 path, one cycle at a time."""

from __future__ import annotations

import math

import numpy as np
import pytest
from dynamixel_sdk import GroupBulkRead, Protocol1PacketHandler

from armctl.errors import CommError, ConfigError, HardwareError, SafetyStop
from armctl.hal.arm import connect
from armctl.hal.calibration import Calibration, JointCalibration
from armctl.hal.port import open_port
from armctl.hal.protocol1 import BulkReader, EachReader, Protocol1Arm, decode_error
from armctl.sim.faults import HW_OVERHEATING, Faults

LINKS = [{"name": "upper", "length": 0.1, "limits": [-2.0, 2.0]},
         {"name": "fore", "length": 0.1, "limits": [-2.0, 2.0]},
         {"name": "hand", "length": 0.06, "limits": [-1.5, 1.5]}]


def p1_config(config_factory, model: str = "AX-12A"):
    return config_factory(
        arm={"links": LINKS},
        servos=[{"id": i, "model": model} for i in (1, 2, 3)],
        bus={"port": "sim", "protocol": 1.0, "latency_timer_ms": 1.0, "retries": 3})


@pytest.fixture(params=["AX-12A", "MX-28"])
def arm(request, config_factory):
    handle = connect(p1_config(config_factory, request.param), quiet=True)
    yield handle
    handle.close(on_exit="torque_off")


@pytest.fixture
def ax(config_factory):
    handle = connect(p1_config(config_factory), quiet=True)
    yield handle
    handle.close(on_exit="torque_off")


def servo(arm, sid):
    return arm.port.chain.servo(sid)


def test_the_error_byte_is_decoded_into_the_e_manual_names() -> None:
    assert decode_error(0x24) == ("overheating", "overload")  # the e-manual's example
    assert decode_error(0x7F) == ("input voltage", "angle limit", "overheating", "range",
                                  "checksum", "overload", "instruction")
    assert decode_error(0) == ()


def test_the_sdk_bulk_read_is_broken_on_protocol_1_and_the_hal_reads_anyway(config_factory):
    """dynamixel-sdk 4.1.0's GroupBulkRead.txPacket passes Protocol 1.0's bulkReadTx a fourth
    argument; the HAL's reader sends the same packet with the handler's signature."""
    port = open_port("sim", servos=[(1, "MX-28"), (2, "MX-28")], protocol=1.0)
    group = GroupBulkRead(port, Protocol1PacketHandler())
    group.addParam(1, 36, 2)
    with pytest.raises(TypeError):
        group.txRxPacket()
    port.is_using = False
    arm = connect(p1_config(config_factory, "MX-28"), quiet=True)
    try:
        assert isinstance(arm._present, BulkReader)
        ticks = arm.read_ticks()
        assert list(ticks) == [servo(arm, i).present_ticks for i in arm.ids]
    finally:
        arm.close()


def test_models_and_units_come_from_the_model_data(config_factory) -> None:
    ax = p1_config(config_factory)
    mx = p1_config(config_factory, "MX-28")
    assert ax.servos[0].model.name == "AX-12A" and mx.servos[0].model.name == "MX-28-P1"
    assert ax.servos[0].model.max_tick == 1023 and mx.servos[0].model.max_tick == 4095
    assert ax.servos[0].model.rad_per_tick == pytest.approx(np.radians(300) / 1023, rel=1e-6)
    with pytest.raises(ConfigError, match=r"servos\[0\]\.model: AX-12A speaks Protocol 1"):
        config_factory(arm={"links": LINKS}, servos=[{"id": i, "model": "AX-12A"}
                                                     for i in (1, 2, 3)])


def test_a_cycle_is_one_sync_write_and_reads_in_the_same_cycle(arm) -> None:
    """AX: one READ per servo (no SYNC READ, no BULK READ); MX: one BULK READ. Bytes per cycle:
    SYNC WRITE 8 + 3N; AX READ 8 + status 8 per servo; MX BULK READ 7 + 3N + status 8 each."""
    arm.enable()
    ax = arm.models[1].name == "AX-12A"
    assert isinstance(arm._present, EachReader if ax else BulkReader)
    counters = arm.port.counters
    counters.reset()
    for k in range(20):
        arm.read_positions()
        arm.write_goals(np.full(3, 0.02 * k))
        arm.clock.sleep(0.01)
    assert counters.tx_packets == 20 * (4 if ax else 2)
    assert counters.rx_packets == 20 * 3
    assert (counters.tx_bytes + counters.rx_bytes) / 20 == (65 if ax else 57)


def test_enable_sets_goal_to_present_and_writes_the_angle_limits(arm) -> None:
    zero = arm.models[1].zero_tick
    hand_moved = [zero + 100, zero - 150, zero + 30]
    for sid, tick in zip(arm.ids, hand_moved, strict=True):
        servo(arm, sid).set_present_ticks(tick)
    held = arm.enable()
    assert [servo(arm, i).goal_ticks for i in arm.ids] == hand_moved
    assert all(servo(arm, i).torque_enabled for i in arm.ids)
    arm.clock.sleep(0.5)
    assert [servo(arm, i).present_ticks for i in arm.ids] == hand_moved
    np.testing.assert_allclose(arm.read_positions(), held)
    for j in arm.calibration.joints:
        s = servo(arm, j.id)
        assert (s.value("CW Angle Limit"), s.value("CCW Angle Limit")) == (j.min_tick, j.max_tick)
        assert s.value("Return Delay Time") == 0
    # the servo itself refuses a goal outside them (angle limit error)
    with pytest.raises(HardwareError, match=r"servo ID 1 \(joint 'upper'\) refused .*angle limit"):
        arm.bus.write(1, arm.models[1].item("Goal Position"),
                      arm.calibration.joints[0].max_tick + 20, "a write of Goal Position")


def test_goals_are_clamped_in_ticks_and_nan_writes_nothing(ax) -> None:
    ax.enable()
    sent = ax.write_goals([10.0, -10.0, np.inf])
    np.testing.assert_allclose(sent, [ax.upper[0], ax.lower[1], ax.upper[2]])
    ticks = [servo(ax, i).goal_ticks for i in ax.ids]
    cal = ax.calibration
    assert ticks == [cal.joints[0].max_tick, cal.joints[1].min_tick, cal.joints[2].max_tick]
    before = ax.port.counters.tx_packets
    with pytest.raises(SafetyStop, match=r"joint 'fore' \(ID 2\) is NaN; nothing was written"):
        ax.write_goals([0.0, np.nan, 0.0])
    assert ax.port.counters.tx_packets == before


def test_enable_refuses_torque_outside_the_calibrated_range(ax) -> None:
    servo(ax, 3).set_present_ticks(1000)
    with pytest.raises(SafetyStop, match=r"joint 'hand' \(ID 3\) is at tick 1000"):
        ax.enable()
    assert not any(servo(ax, i).torque_enabled for i in ax.ids)


def test_the_speed_limit_is_moving_speed_in_the_models_units(ax) -> None:
    ax.enable()
    unit = ax.models[1].units["Moving Speed"].scale  # AX-12A: 0.111 rpm
    assert servo(ax, 1).value("Moving Speed") == math.ceil(ax.config.control.max_speed / unit)


def test_no_watchdog_exists_and_hold_keeps_the_last_goal(ax) -> None:
    ax.enable()
    ax.arm_watchdog(0.5)
    assert ax.watchdog_s is None and ax.watchdog_tripped() == ()
    ax.write_goals([0.3, 0.2, 0.1])
    ax.clock.sleep(2.0)  # no instruction for 2 s: nothing stops a Protocol 1.0 servo
    np.testing.assert_allclose(ax.read_positions(), [0.3, 0.2, 0.1], atol=2 * 0.0052)
    assert all(servo(ax, i).torque_enabled for i in ax.ids)


def test_long_move_completes_under_five_percent_dropped_status(arm) -> None:
    arm.port.chain.set_faults(Faults(drop_status=0.05, seed=7))
    arm.enable()
    start = arm.read_positions()
    goal = np.array([1.2, -1.0, 0.8])
    for k in range(1, 301):
        arm.read_positions()
        arm.write_goals(start + (goal - start) * min(1.0, k / 200))
        arm.clock.sleep(0.01)
    np.testing.assert_allclose(arm.read_positions(), goal, atol=2 * arm.models[1].rad_per_tick)
    assert arm.bus.retried > 10 and arm.port.chain.stats.dropped_status > 10


def test_a_hardware_error_stops_the_cycle_it_appears_in_with_one_line(arm) -> None:
    arm.enable()
    arm.read_positions()
    arm.port.chain.set_faults(Faults(hardware_errors={2: HW_OVERHEATING}))
    with pytest.raises(HardwareError) as err:
        arm.read_positions()
    message = str(err.value)
    assert "servo ID 2 (joint 'fore') reports a hardware error: overheating" in message
    assert "\n" not in message


def test_an_unplugged_servo_is_a_comm_error_naming_it_within_one_cycle(arm) -> None:
    arm.enable()
    arm.port.chain.set_faults(Faults(unplugged=frozenset({3})))
    t0 = arm.clock.now()
    with pytest.raises(CommError, match=r"servo ID 3 \(joint 'hand'\) did not answer .*4 tries"):
        arm.read_positions()
    assert arm.clock.now() - t0 < 4 * 0.0045 + 3 * 0.001  # 4 timeouts (+ the other reads)


def test_torque_limit_is_re_armed_on_enable_after_an_alarm_shutdown(ax) -> None:
    ax.enable()
    s = servo(ax, 2)
    s.set_temperature(80)  # over the AX-12A's 70 °C limit: alarm shutdown, Torque Limit 0
    with pytest.raises(HardwareError, match="overheating"):
        ax.read_positions()
    assert s.value("Torque Limit") == 0
    s.set_temperature(30)
    ax.enable()
    assert s.value("Torque Limit") == s.value("Max Torque") and s.torque_enabled


def test_status_decodes_voltage_load_and_error_flags(ax) -> None:
    ax.enable()
    servo(ax, 1).set_supply_voltage(5.0)  # under the AX-12A's 6 V Min Voltage Limit (60)
    first, second = ax.status()[:2]
    assert first.voltage_v == pytest.approx(5.0) and "input voltage" in first.hardware_errors
    assert second.voltage_v == pytest.approx(12.0) and second.hardware_errors == ()
    assert second.load_percent is not None and second.current_ma is None and second.torque_on


def test_protocol1_arm_refuses_a_calibration_of_another_model(config_factory) -> None:
    config = p1_config(config_factory)
    from armctl.servo_models import model_by_name

    mx = model_by_name("MX-28", 1.0)
    joints = tuple(JointCalibration(n, i, mx, 2048, 1, 1000, 3000)
                   for n, i in (("upper", 1), ("fore", 2), ("hand", 3)))
    with pytest.raises(ConfigError, match="calibrated for MX-28-P1 but the servo reports AX-12A"):
        connect(config, calibration=Calibration("x", joints), quiet=True)


def test_ping_reads_model_and_firmware(ax) -> None:
    ping = ax.bus.ping(2)
    assert (ping.id, ping.model_name, ping.firmware) == (2, "AX-12A", servo(ax, 2).firmware)
    assert isinstance(ax, Protocol1Arm)


@pytest.mark.parametrize("model, minimum, trips", [("AX-12A", 65, 3), ("MX-28", 57, 1)])
def test_bench_bus_counts_the_protocol_1_minimum_per_cycle(model, minimum, trips) -> None:
    from armctl.bench.bus import protocol_minimum_bytes, run

    assert protocol_minimum_bytes(3, model) == minimum
    result = run(3, cycles=20, model=model, protocol=1.0)
    assert result.bytes_per_cycle == result.protocol_minimum == minimum
    assert result.round_trips == trips and result.handler == "Protocol1PacketHandler"
    assert set(result.wire_us_per_cycle) == {"1M"}  # neither runs at 4 Mbaud
    assert result.wire_us_per_cycle["1M"] == pytest.approx(minimum * 10.0)


def test_a_locked_eeprom_is_named_with_the_way_out(ax) -> None:
    servo(ax, 2).set_value("Lock", 1)
    with pytest.raises(HardwareError, match=r"servo ID 2 \(joint 'fore'\) has its EEPROM locked "
                                            r"\(Lock is 1\) and needs Return Delay Time, CW "
                                            r"Angle Limit, CCW Angle Limit written; power-cycle"):
        ax.enable()
    assert not any(servo(ax, i).torque_enabled for i in ax.ids)
