"""Simulated servo behaviour a host notices, exercised through the real dynamixel_sdk."""

from __future__ import annotations

import math

import pytest
from dynamixel_sdk import (
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    GroupBulkRead,
    GroupSyncRead,
    PacketHandler,
)

from armctl.servo_models import ServoModel, known_models
from armctl.sim import SimChain, SimPortHandler
from armctl.sim.faults import HW_OVERLOAD
from armctl.sim.protocol import ALERT_BIT, ErrorCode

ph = PacketHandler(2.0)
TORQUE, GOAL, PRESENT, MOVING = 64, 116, 132, 122
PROFILE_ACC, PROFILE_VEL, WATCHDOG = 108, 112, 98


@pytest.fixture
def rig() -> tuple[SimChain, SimPortHandler]:
    chain = SimChain.from_servos([(1, "XL430-W250"), (2, "XL430-W250"), (3, "XL430-W250")],
                                 positions=[1000, 2048, 3000])
    port = SimPortHandler(chain)
    assert port.openPort()
    return chain, port


def _ok(result: tuple) -> None:
    assert result[-2:] == (COMM_SUCCESS, 0), ph.getRxPacketError(result[-1])


# ---------------------------------------------------------------- access rules and limits
def test_eeprom_is_locked_while_torque_is_on(rig) -> None:
    chain, port = rig
    _ok(ph.write4ByteTxRx(port, 1, 48, 3500))  # Max Position Limit, torque off: fine
    _ok(ph.write1ByteTxRx(port, 1, TORQUE, 1))
    assert ph.write4ByteTxRx(port, 1, 48, 3000) == (COMM_SUCCESS, ErrorCode.ACCESS)
    assert ph.write1ByteTxRx(port, 1, 11, 1) == (COMM_SUCCESS, ErrorCode.ACCESS)  # Op. Mode
    assert chain.servo(1).value("Max Position Limit") == 3500


def test_read_only_items_refuse_writes(rig) -> None:
    chain, port = rig
    for address, size in ((0, 2), (6, 1), (70, 1), (122, 1), (132, 4), (146, 1)):
        write = {1: ph.write1ByteTxRx, 2: ph.write2ByteTxRx, 4: ph.write4ByteTxRx}[size]
        assert write(port, 1, address, 1) == (COMM_SUCCESS, ErrorCode.ACCESS), address
    assert chain.servo(1).value("Model Number") == 1060


def test_goal_outside_position_limits_is_a_data_limit_error(rig) -> None:
    chain, port = rig
    _ok(ph.write4ByteTxRx(port, 1, 52, 1000))  # Min Position Limit
    _ok(ph.write4ByteTxRx(port, 1, 48, 3000))  # Max Position Limit
    assert ph.write4ByteTxRx(port, 1, GOAL, 3001) == (COMM_SUCCESS, ErrorCode.DATA_LIMIT)
    assert ph.write4ByteTxRx(port, 1, GOAL, 999) == (COMM_SUCCESS, ErrorCode.DATA_LIMIT)
    _ok(ph.write4ByteTxRx(port, 1, GOAL, 3000))
    assert chain.servo(1).goal_ticks == 3000


def test_out_of_range_values_are_data_range_errors(rig) -> None:
    _, port = rig
    assert ph.write1ByteTxRx(port, 1, 68, 3) == (COMM_SUCCESS, ErrorCode.DATA_RANGE)  # SRL
    assert ph.write1ByteTxRx(port, 1, 7, 253) == (COMM_SUCCESS, ErrorCode.DATA_RANGE)  # ID
    assert ph.write4ByteTxRx(port, 1, PROFILE_VEL, 40000) == (COMM_SUCCESS,
                                                              ErrorCode.DATA_RANGE)


def test_partial_item_write_is_a_data_length_error(rig) -> None:
    _, port = rig
    assert ph.write2ByteTxRx(port, 1, GOAL, 100) == (COMM_SUCCESS, ErrorCode.DATA_LENGTH)


def test_defaults_match_the_e_manual(rig) -> None:
    chain, port = rig
    assert ph.read1ByteTxRx(port, 1, 9) == (250, COMM_SUCCESS, 0)  # Return Delay Time 500 us
    assert ph.read1ByteTxRx(port, 1, 68) == (2, COMM_SUCCESS, 0)  # Status Return Level
    assert ph.read4ByteTxRx(port, 1, 48) == (4095, COMM_SUCCESS, 0)
    assert ph.read4ByteTxRx(port, 1, 52) == (0, COMM_SUCCESS, 0)
    assert ph.read1ByteTxRx(port, 1, WATCHDOG) == (0, COMM_SUCCESS, 0)
    assert ph.read1ByteTxRx(port, 1, 11) == (3, COMM_SUCCESS, 0)  # position control mode
    assert ph.read1ByteTxRx(port, 1, 8) == (3, COMM_SUCCESS, 0)  # 1 Mbaud, as the chain runs
    assert ph.read4ByteTxRx(port, 1, GOAL) == (1000, COMM_SUCCESS, 0)  # goal = present at boot


# ---------------------------------------------------------------- motion
def _move(port: SimPortHandler, servo_id: int, goal: int, vel: int, acc: int) -> None:
    _ok(ph.write4ByteTxRx(port, servo_id, PROFILE_ACC, acc))
    _ok(ph.write4ByteTxRx(port, servo_id, PROFILE_VEL, vel))
    _ok(ph.write1ByteTxRx(port, servo_id, TORQUE, 1))
    _ok(ph.write4ByteTxRx(port, servo_id, GOAL, goal))


def test_trapezoid_reaches_the_goal_in_the_profile_time(rig) -> None:
    chain, port = rig
    vel, acc = 50, 10  # 11.45 rev/min, 2145.77 rev/min^2
    _move(port, 1, 3000, vel, acc)
    t0 = port.clock.now()
    v = vel * 0.229 * 2 * math.pi / 60  # rad/s
    a = acc * 214.577 * 2 * math.pi / 3600  # rad/s^2
    distance = 2000 * chain.servo(1).model.rad_per_tick
    expected = distance / v + v / a  # trapezoid: cruise time plus one ramp
    samples = []
    while ph.read1ByteTxRx(port, 1, MOVING)[0] == 1:
        port.clock.sleep(0.005)
        pos, result, _ = ph.read4ByteTxRx(port, 1, PRESENT)
        speed, _, _ = ph.read4ByteTxRx(port, 1, 128)
        samples.append((port.clock.now() - t0, pos, speed))
        assert port.clock.now() - t0 < 2 * expected, "never arrived"
    arrived = port.clock.now() - t0
    assert arrived == pytest.approx(expected, abs=0.01)
    assert chain.servo(1).present_ticks == 3000
    assert max(s for _, _, s in samples) == vel  # cruises at exactly Profile Velocity
    positions = [p for _, p, _ in samples]
    assert positions == sorted(positions)  # no overshoot, no going back


def test_moving_flag_and_present_velocity_while_moving(rig) -> None:
    chain, port = rig
    _move(port, 2, 3048, 100, 0)
    port.clock.sleep(0.2)
    assert ph.read1ByteTxRx(port, 2, MOVING) == (1, COMM_SUCCESS, 0)
    assert ph.read4ByteTxRx(port, 2, 128) == (100, COMM_SUCCESS, 0)
    load, _, _ = ph.read2ByteTxRx(port, 2, 126)
    assert 0 < load < 1000


def test_zero_profile_means_fast_but_not_instant(rig) -> None:
    chain, port = rig
    _move(port, 1, 3000, 0, 0)
    port.clock.sleep(0.05)
    halfway = chain.servo(1).present_ticks
    assert 1000 < halfway < 3000  # the Velocity Limit (265 = 60.7 rev/min) caps the speed
    port.clock.sleep(1.0)
    assert chain.servo(1).present_ticks == 3000


def test_torque_off_servo_does_not_move_but_can_be_moved_by_hand(rig) -> None:
    chain, port = rig
    _ok(ph.write4ByteTxRx(port, 1, GOAL, 3000))
    port.clock.sleep(2.0)
    assert ph.read4ByteTxRx(port, 1, PRESENT) == (1000, COMM_SUCCESS, 0)
    chain.servo(1).set_present_ticks(1500)
    assert ph.read4ByteTxRx(port, 1, PRESENT) == (1500, COMM_SUCCESS, 0)


def test_torque_on_servo_returns_after_being_pushed(rig) -> None:
    chain, port = rig
    _move(port, 2, 2048, 0, 0)
    chain.servo(2).set_present_ticks(2200)
    port.clock.sleep(0.5)
    assert ph.read4ByteTxRx(port, 2, PRESENT) == (2048, COMM_SUCCESS, 0)


def test_sync_read_sees_all_servos_move_together(rig) -> None:
    chain, port = rig
    for sid in (1, 2, 3):
        _move(port, sid, 2048, 0, 0)
    port.clock.sleep(1.0)
    group = GroupSyncRead(port, ph, PRESENT, 4)
    for sid in (1, 2, 3):
        group.addParam(sid)
    assert group.txRxPacket() == COMM_SUCCESS
    assert [group.getData(s, PRESENT, 4) for s in (1, 2, 3)] == [2048, 2048, 2048]


def test_fast_sync_read_answers_in_one_packet(rig) -> None:
    chain, port = rig
    port.trace = []
    group = GroupSyncRead(port, ph, PRESENT, 4)
    for sid in (1, 2, 3):
        group.addParam(sid)
    assert group.fastSyncRead() == COMM_SUCCESS
    assert [group.getData(s, PRESENT, 4) for s in (1, 2, 3)] == [1000, 2048, 3000]
    assert [d for d, _ in port.trace] == ["tx", "rx"]


def test_fast_bulk_read_answers_in_one_packet(rig) -> None:
    chain, port = rig
    chain.servo(2).set_temperature(31)
    port.trace = []
    group = GroupBulkRead(port, ph)
    assert group.addParam(1, PRESENT, 4) and group.addParam(2, 146, 1)
    assert group.addParam(3, PRESENT, 4)
    assert group.fastBulkRead() == COMM_SUCCESS
    assert (group.getData(1, PRESENT, 4), group.getData(2, 146, 1),
            group.getData(3, PRESENT, 4)) == (1000, 31, 3000)
    assert [d for d, _ in port.trace] == ["tx", "rx"]


# ---------------------------------------------------------------- watchdog, reboot, reset
def test_bus_watchdog_stops_the_servo_and_reads_minus_one(rig) -> None:
    chain, port = rig
    _move(port, 1, 3000, 50, 0)
    _ok(ph.write1ByteTxRx(port, 1, WATCHDOG, 5))  # 100 ms
    port.clock.sleep(0.05)
    _ok(ph.read4ByteTxRx(port, 1, PRESENT))  # any instruction feeds the watchdog
    port.clock.sleep(0.09)
    assert chain.servo(1).value("Bus Watchdog") == 5
    port.clock.sleep(0.02)  # now 110 ms of silence
    stopped_at = chain.servo(1).present_ticks
    assert chain.servo(1).value("Bus Watchdog") == -1
    assert chain.servo(1).goal_ticks == stopped_at
    assert ph.read1ByteTxRx(port, 1, WATCHDOG) == (0xFF, COMM_SUCCESS, 0)
    port.clock.sleep(1.0)
    assert abs(chain.servo(1).present_ticks - stopped_at) <= 1
    # Goal writes answer Data Range Error until the watchdog is cleared with 0.
    assert ph.write4ByteTxRx(port, 1, GOAL, 3000) == (COMM_SUCCESS, ErrorCode.DATA_RANGE)
    _ok(ph.write1ByteTxRx(port, 1, WATCHDOG, 0))
    _ok(ph.write4ByteTxRx(port, 1, GOAL, 3000))


def test_watchdog_sleeps_while_torque_is_off(rig) -> None:
    chain, port = rig
    _ok(ph.write1ByteTxRx(port, 1, WATCHDOG, 1))
    port.clock.sleep(5.0)
    assert chain.servo(1).value("Bus Watchdog") == 1


def test_reboot_restores_ram_keeps_eeprom_and_position(rig) -> None:
    chain, port = rig
    _ok(ph.write4ByteTxRx(port, 1, 48, 3500))
    _move(port, 1, 1200, 0, 0)
    port.clock.sleep(1.0)
    _ok(ph.reboot(port, 1))
    servo = chain.servo(1)
    assert not servo.torque_enabled
    assert servo.value("Profile Velocity") == 0
    assert servo.value("Max Position Limit") == 3500
    assert servo.present_ticks == 1200 and servo.goal_ticks == 1200


def test_factory_reset_options(rig) -> None:
    chain, port = rig
    _ok(ph.write1ByteTxRx(port, 3, 7, 9))  # ID 3 -> 9
    _ok(ph.write1ByteTxRx(port, 9, 9, 0))  # Return Delay Time 0
    _ok(ph.factoryReset(port, 9, 0x02))  # keep ID and baud rate
    assert chain.servo(9).value("Return Delay Time") == 250
    _ok(ph.factoryReset(port, 9, 0x01))  # keep ID, baud back to 57600: gone from 1 Mbaud
    assert ph.ping(port, 9)[1] == COMM_RX_TIMEOUT
    assert port.setBaudRate(57600)
    assert ph.ping(port, 9)[:2] == (1060, COMM_SUCCESS)
    _ok(ph.factoryReset(port, 9, 0xFF))  # everything, ID too
    assert ph.ping(port, 1)[:2] == (1060, COMM_SUCCESS)  # answers as ID 1 at 57600
    assert ph.ping(port, 9)[1] == COMM_RX_TIMEOUT
    assert [s.id for s in chain.servos].count(1) == 2  # the original ID 1 still at 1 Mbaud


def test_broadcast_factory_reset_all_is_ignored(rig) -> None:
    chain, port = rig
    _ok(ph.write1ByteTxRx(port, 2, 9, 0))
    assert ph.factoryReset(port, 254, 0xFF)[0] == COMM_SUCCESS
    assert chain.servo(2).value("Return Delay Time") == 0


def test_reg_write_then_broadcast_action_moves_together(rig) -> None:
    chain, port = rig
    for sid in (1, 3):
        _ok(ph.write1ByteTxRx(port, sid, TORQUE, 1))
        _ok(ph.regWriteTxRx(port, sid, GOAL, 4, [0x00, 0x08, 0, 0]))  # 2048
    port.clock.sleep(0.5)
    assert chain.servo(1).present_ticks == 1000  # registered, not executed
    assert ph.action(port, 254) == COMM_SUCCESS
    port.clock.sleep(1.0)
    assert chain.servo(1).present_ticks == chain.servo(3).present_ticks == 2048


def test_action_without_reg_write_is_an_instruction_error(rig) -> None:
    chain, port = rig
    port.trace = []
    ph.action(port, 1)
    port.clock.sleep(0.01)
    status = port.trace[-1][1]
    assert status[8] == ErrorCode.INSTRUCTION


# ---------------------------------------------------------------- hardware errors
def test_overload_turns_torque_off_and_sets_the_alert_bit(rig) -> None:
    chain, port = rig
    _move(port, 1, 3000, 0, 0)
    port.clock.sleep(0.05)
    chain.servo(1).raise_hardware_error(HW_OVERLOAD)
    position, result, error = ph.read4ByteTxRx(port, 1, PRESENT)
    assert result == COMM_SUCCESS and error & ALERT_BIT
    assert ph.read1ByteTxRx(port, 1, 70)[0] == HW_OVERLOAD
    assert ph.read1ByteTxRx(port, 1, TORQUE)[0] == 0
    port.clock.sleep(1.0)
    assert chain.servo(1).present_ticks == position  # no more motion
    _, error = ph.reboot(port, 1)
    assert error & ALERT_BIT  # the reboot's own status still reports the alert
    assert ph.read1ByteTxRx(port, 1, 70) == (0, COMM_SUCCESS, 0)


def test_overheating_from_the_temperature_limit(rig) -> None:
    chain, port = rig
    chain.servo(2).set_temperature(90)  # Temperature Limit 72 on XL430
    value, result, error = ph.read1ByteTxRx(port, 2, 146)
    assert value == 90 and error & ALERT_BIT
    assert ph.read1ByteTxRx(port, 2, 70)[0] & 0x04


@pytest.mark.parametrize("model", [m for m in known_models() if m.protocol == 2.0],
                         ids=lambda m: m.name)
def test_every_model_the_sdk_knows_answers_and_moves(model: ServoModel) -> None:
    """The table is built from each model's SDK file, so even PRO/Y-series layouts work."""
    chain = SimChain.from_servos([(1, model.name)])
    port = SimPortHandler(chain)
    port.openPort()
    assert ph.ping(port, 1)[:2] == (model.number, COMM_SUCCESS)
    goal_item, present_item = model.item("Goal Position"), model.item("Present Position")
    target = model.zero_tick + (model.max_tick - model.zero_tick) // 4
    _ok(ph.write1ByteTxRx(port, 1, model.item("Torque Enable").address, 1))
    write = {2: ph.write2ByteTxRx, 4: ph.write4ByteTxRx}[goal_item.size]
    _ok(write(port, 1, goal_item.address, target & 0xFFFFFFFF))
    port.clock.sleep(30.0)
    read = {2: ph.read2ByteTxRx, 4: ph.read4ByteTxRx}[present_item.size]
    value, result, _ = read(port, 1, present_item.address)
    signed = value - (1 << 32) if present_item.size == 4 and value >= 1 << 31 else value
    assert (signed, result) == (target, COMM_SUCCESS)


def test_chain_factory_positions_and_errors() -> None:
    chain = SimChain.from_servos([(4, "XL430-W250"), (9, "xl330_m288")], positions={9: 100})
    assert (chain.servo(4).present_ticks, chain.servo(9).present_ticks) == (2048, 100)
    assert chain.servo(9).model.name == "XL330-M288"
    with pytest.raises(KeyError, match="IDs: \\[4, 9\\]"):
        chain.servo(5)
    with pytest.raises(ValueError, match="duplicate"):
        SimChain.from_servos([(1, "XL430-W250"), (1, "XL430-W250")])
    with pytest.raises(ValueError, match="2 positions for 1 servos"):
        SimChain.from_servos([(1, "XL430-W250")], positions=[1, 2])
