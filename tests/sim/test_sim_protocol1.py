"""Protocol 1.0 servos (AX-12A, AX-18A, MX-*-P1): the same servo model behind the other framing,
driven through the SDK's Protocol1PacketHandler."""

from __future__ import annotations

import math

import pytest
from dynamixel_sdk import (
    COMM_RX_CORRUPT,
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    GroupSyncWrite,
    PacketHandler,
)

from armctl.errors import ConfigError
from armctl.servo_models import PROTOCOL1_ERROR_BITS, known_models, protocol1_error_names
from armctl.sim import Faults, SimChain, SimPortHandler
from armctl.sim.protocol1 import build_instruction

ph = PacketHandler(1.0)
ANGLE_LIMIT = PROTOCOL1_ERROR_BITS["angle limit"]
RANGE = PROTOCOL1_ERROR_BITS["range"]


def _rig(servos=((1, "AX-12A"), (2, "AX-12A")), **kwargs) -> tuple[SimChain, SimPortHandler]:
    chain = SimChain.from_servos(list(servos), **kwargs)
    port = SimPortHandler(chain, trace=True)
    assert port.openPort()
    return chain, port


def _ok(result: tuple) -> None:
    assert tuple(result[-2:]) == (COMM_SUCCESS, 0), result


@pytest.mark.parametrize("model", [m for m in known_models() if m.protocol == 1.0],
                         ids=lambda m: m.name)
def test_every_protocol1_model_answers_and_moves(model) -> None:
    chain, port = _rig([(1, model.name)])
    assert chain.protocol == 1.0
    assert ph.ping(port, 1) == (model.number, COMM_SUCCESS, 0)
    target = model.zero_tick + (model.max_tick - model.zero_tick) // 4
    _ok(ph.write1ByteTxRx(port, 1, 24, 1))
    _ok(ph.write2ByteTxRx(port, 1, 30, target))
    port.clock.sleep(5.0)
    assert ph.read2ByteTxRx(port, 1, 36) == (target, COMM_SUCCESS, 0)
    assert ph.read1ByteTxRx(port, 1, 46) == (0, COMM_SUCCESS, 0)  # Moving: done


def test_moving_speed_sets_the_speed_and_present_speed_reports_it() -> None:
    chain, port = _rig()
    _ok(ph.write1ByteTxRx(port, 1, 24, 1))
    _ok(ph.write2ByteTxRx(port, 1, 32, 300))  # 300 x 0.111 rpm = 33.3 rpm
    _ok(ph.write2ByteTxRx(port, 1, 30, 812))  # 300 ticks = 88 deg away
    port.clock.sleep(0.2)
    speed, result, _ = ph.read2ByteTxRx(port, 1, 38)
    assert (speed, result) == (300, COMM_SUCCESS)  # CCW: direction bit clear
    seconds = math.radians(300 * 300 / 1023) / (300 * 0.111 * 2 * math.pi / 60)
    port.clock.sleep(seconds - 0.2 + 0.01)
    assert chain.servo(1).present_ticks == 812
    _ok(ph.write2ByteTxRx(port, 1, 30, 512))
    port.clock.sleep(0.2)
    assert ph.read2ByteTxRx(port, 1, 38)[0] == 1024 + 300  # CW: bit 10 set


def test_moving_speed_zero_is_the_no_load_speed() -> None:
    chain, port = _rig()
    _ok(ph.write1ByteTxRx(port, 1, 24, 1))
    _ok(ph.write2ByteTxRx(port, 1, 30, 1000))
    port.clock.sleep(0.1)
    rpm = ph.read2ByteTxRx(port, 1, 38)[0] * 0.111
    assert rpm == pytest.approx(59, abs=0.2)  # AX-12A: 59 rpm at 12 V


def test_goal_outside_the_angle_limits_is_an_angle_limit_error() -> None:
    chain, port = _rig()
    _ok(ph.write2ByteTxRx(port, 1, 6, 200))  # CW Angle Limit
    _ok(ph.write2ByteTxRx(port, 1, 8, 800))  # CCW Angle Limit
    _ok(ph.write1ByteTxRx(port, 1, 24, 1))
    assert ph.write2ByteTxRx(port, 1, 30, 900) == (COMM_SUCCESS, ANGLE_LIMIT)
    assert chain.servo(1).goal_ticks == 512  # refused, not clipped
    assert ph.write2ByteTxRx(port, 1, 30, 2000) == (COMM_SUCCESS, ANGLE_LIMIT)
    assert ph.write1ByteTxRx(port, 1, 16, 3) == (COMM_SUCCESS, RANGE)  # Status Return Level


def test_lock_freezes_the_eeprom_until_a_reset_and_torque_does_not() -> None:
    chain, port = _rig()
    _ok(ph.write1ByteTxRx(port, 1, 24, 1))
    _ok(ph.write1ByteTxRx(port, 1, 5, 0))  # EEPROM with torque on: allowed in Protocol 1.0
    _ok(ph.write1ByteTxRx(port, 1, 47, 1))
    assert ph.write1ByteTxRx(port, 1, 5, 10) == (COMM_SUCCESS, RANGE)
    assert ph.write1ByteTxRx(port, 1, 47, 0) == (COMM_SUCCESS, RANGE)
    _ok(ph.write2ByteTxRx(port, 1, 30, 600))  # RAM still writable
    _ok(ph.factoryReset(port, 1))
    assert chain.servo(1).value("Lock") == 0 and chain.servo(1).value("Return Delay Time") == 250


def test_status_return_level_and_broadcasts() -> None:
    chain, port = _rig()
    _ok(ph.write1ByteTxRx(port, 1, 16, 1))
    port.trace.clear()
    assert ph.write1ByteTxOnly(port, 1, 25, 1) == COMM_SUCCESS
    port.clock.sleep(0.01)
    assert [d for d, _ in port.trace] == ["tx"]  # level 1: no status for a write
    assert ph.read1ByteTxRx(port, 1, 25) == (1, COMM_SUCCESS, 0)
    _ok(ph.write1ByteTxRx(port, 2, 16, 0))
    assert ph.read1ByteTxRx(port, 2, 25)[1] == COMM_RX_TIMEOUT  # level 0: only PING answers
    assert ph.ping(port, 2)[1] in (COMM_SUCCESS, COMM_RX_TIMEOUT)  # PING answers...
    port.trace.clear()
    port.writePort(build_instruction(2, 0x01))
    port.clock.sleep(0.01)
    assert [d for d, _ in port.trace] == ["tx", "rx"]  # ...even at level 0


def test_checksum_and_instruction_errors() -> None:
    chain, port = _rig()
    bad = bytearray(build_instruction(1, 0x03, bytes((25, 1))))
    bad[-1] ^= 0xFF
    port.trace.clear()
    port.writePort(bytes(bad))
    port.clock.sleep(0.01)
    status = port.trace[-1][1]
    assert status[4] == PROTOCOL1_ERROR_BITS["checksum"] and chain.servo(1).value("LED") == 0
    assert ph.action(port, 1) == COMM_SUCCESS  # nothing registered
    port.clock.sleep(0.01)
    assert protocol1_error_names(port.trace[-1][1][4]) == ("instruction",)
    port.writePort(build_instruction(1, 0x55))
    port.clock.sleep(0.01)
    assert protocol1_error_names(port.trace[-1][1][4]) == ("instruction",)


def test_alarm_shutdown_zeroes_the_torque_limit_and_errors_are_live_conditions() -> None:
    chain, port = _rig()
    _ok(ph.write1ByteTxRx(port, 1, 24, 1))
    chain.servo(1).set_temperature(75)  # Temperature Limit 70; Shutdown 0x24 has overheating
    value, result, error = ph.read2ByteTxRx(port, 1, 34)
    assert (value, result) == (0, COMM_SUCCESS)  # Torque Limit -> 0
    assert protocol1_error_names(error) == ("overheating",)
    assert ph.read1ByteTxRx(port, 1, 24)[0] == 1  # Torque Enable stays 1
    assert ph.write2ByteTxRx(port, 1, 30, 700) == (COMM_SUCCESS, 0x04)  # still hot
    port.clock.sleep(1.0)
    assert chain.servo(1).present_ticks == 512  # no output
    chain.servo(1).set_temperature(40)
    _ok(ph.write2ByteTxRx(port, 1, 34, 1023))  # cooled: the error bit is gone, torque back
    port.clock.sleep(1.0)
    assert chain.servo(1).present_ticks == 700


def test_low_voltage_and_injected_overload() -> None:
    chain, port = _rig(faults=Faults(hardware_errors={2: 0x20}))
    chain.servo(1).set_supply_voltage(5.5)  # Min Voltage Limit 6.0 V
    assert protocol1_error_names(ph.read1ByteTxRx(port, 1, 42)[2]) == ("input voltage",)
    assert ph.read1ByteTxRx(port, 1, 42)[0] == 55
    assert protocol1_error_names(ph.ping(port, 2)[2]) == ("overload",)


def test_wheel_mode_spins_at_the_signed_moving_speed() -> None:
    chain, port = _rig()
    _ok(ph.write2ByteTxRx(port, 1, 6, 0))
    _ok(ph.write2ByteTxRx(port, 1, 8, 0))
    _ok(ph.write1ByteTxRx(port, 1, 24, 1))
    _ok(ph.write2ByteTxRx(port, 1, 32, 1024 + 100))  # CW at 100 units
    port.clock.sleep(0.5)
    assert ph.read2ByteTxRx(port, 1, 38)[0] == 1024 + 100
    assert chain.servo(1).present_ticks < 512


def test_sync_write_moves_several_and_bulk_read_is_mx_only() -> None:
    chain, port = _rig()
    group = GroupSyncWrite(port, ph, 24, 1)
    assert group.addParam(1, [1]) and group.addParam(2, [1])
    assert group.txPacket() == COMM_SUCCESS
    assert all(chain.servo(s).torque_enabled for s in (1, 2))
    port.trace.clear()
    assert ph.bulkReadTx(port, [2, 1, 36, 2, 2, 36], 6) == COMM_SUCCESS
    port.clock.sleep(0.01)
    assert [d for d, _ in port.trace] == ["tx"]  # AX servos have no BULK READ


def test_the_bus_speaks_one_protocol() -> None:
    with pytest.raises(ValueError, match="mix"):
        SimChain.from_servos([(1, "AX-12A"), (2, "XL430-W250")])
    with pytest.raises(ConfigError, match="Protocol 2"):
        SimChain.from_servos([(1, "XL430-W250")], protocol=1.0)
    chain, port = _rig()
    assert PacketHandler(2.0).ping(port, 1)[1] == COMM_RX_TIMEOUT  # 2.0 packets are noise


def test_baud_rate_register_within_three_percent() -> None:
    chain, port = _rig(baudrate=57600)
    assert chain.servo(1).value("Baud Rate") == 34  # 2 Mbps / 35 = 57143 bit/s
    assert ph.ping(port, 1)[1] == COMM_SUCCESS
    port.setBaudRate(115200)
    assert ph.ping(port, 1)[1] == COMM_RX_TIMEOUT
    port.setBaudRate(57600)
    _ok(ph.write1ByteTxRx(port, 1, 4, 16))  # 117647 bit/s: 2.1 % off 115200, still heard
    port.setBaudRate(115200)
    assert ph.ping(port, 1)[1] == COMM_SUCCESS


def test_factory_fresh_servos_share_id_1_and_collide() -> None:
    chain = SimChain.factory_fresh(["AX-12A", "AX-12A", "AX-12A"])
    port = SimPortHandler(chain)
    assert port.openPort() and port.baudrate == 1_000_000  # AX factory rate (Baud Rate 1)
    assert ph.ping(port, 1)[1] == COMM_RX_CORRUPT  # three answers on top of each other
    chain.connect_only(0)
    assert ph.ping(port, 1) == (12, COMM_SUCCESS, 0)
    _ok(ph.write1ByteTxRx(port, 1, 3, 2))
    chain.connect_only(0, 1)
    assert ph.ping(port, 2) == (12, COMM_SUCCESS, 0) and ph.ping(port, 1)[:2] == (12, 0)
    chain.disconnect(1)
    assert ph.ping(port, 1)[1] == COMM_RX_TIMEOUT
    assert [s.id for s in chain.servos] == [2, 1, 1]

