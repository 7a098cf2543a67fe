"""What real X-series servos do that a lenient stand-in would not (issue 9): the one-turn wrap,
the Homing Offset limit, Goal PWM, Secondary ID, Control Table Backup, and a hand that moves
limp joints."""

from __future__ import annotations

import math

import pytest
from dynamixel_sdk import COMM_RX_TIMEOUT, COMM_SUCCESS, PacketHandler

from armctl.sim import Hand, SimChain, SimPortHandler
from armctl.sim.protocol import ErrorCode, build_instruction, split_packets

ph = PacketHandler(2.0)
MODE, HOMING, TORQUE, GOAL_PWM, GOAL_VEL, GOAL, PRESENT = 11, 20, 64, 100, 104, 116, 132


def _rig(**kwargs) -> tuple[SimChain, SimPortHandler]:
    chain = SimChain.from_servos([(1, "XL430-W250"), (2, "XL430-W250")], **kwargs)
    port = SimPortHandler(chain, trace=True)
    assert port.openPort()
    return chain, port


def _ok(result: tuple) -> None:
    assert tuple(result[-2:]) == (COMM_SUCCESS, 0), result


def _present(port: SimPortHandler, sid: int = 1) -> int:
    value, result, _ = ph.read4ByteTxRx(port, sid, PRESENT)
    assert result == COMM_SUCCESS
    return value - (1 << 32) if value >= 1 << 31 else value


def _extended_to(chain: SimChain, port: SimPortHandler, ticks: int) -> None:
    _ok(ph.write1ByteTxRx(port, 1, MODE, 4))  # extended position
    _ok(ph.write1ByteTxRx(port, 1, TORQUE, 1))
    _ok(ph.write4ByteTxRx(port, 1, GOAL, ticks))
    port.clock.sleep(10.0)
    assert _present(port) == ticks


def test_reboot_wraps_present_position_into_one_turn() -> None:
    chain, port = _rig()
    _extended_to(chain, port, 5000)
    _ok(ph.reboot(port, 1))
    assert _present(port) == 5000 - 4096
    _extended_to(chain, port, -300)
    _ok(ph.reboot(port, 1))
    assert _present(port) == 4096 - 300


def test_torque_on_in_position_mode_wraps() -> None:
    chain, port = _rig()
    chain.servo(1).set_present_ticks(4096 + 1000)  # turned a whole turn by hand while limp
    assert _present(port) == 5096
    _ok(ph.write4ByteTxRx(port, 1, GOAL, 1000))
    _ok(ph.write1ByteTxRx(port, 1, TORQUE, 1))
    assert _present(port) == 1000


def test_a_mode_change_to_position_wraps() -> None:
    chain, port = _rig()
    _extended_to(chain, port, 9000)
    _ok(ph.write1ByteTxRx(port, 1, TORQUE, 0))
    _ok(ph.write1ByteTxRx(port, 1, MODE, 3))
    assert _present(port) == 9000 - 2 * 4096
    assert ph.read4ByteTxRx(port, 1, GOAL)[0] == 9000 - 2 * 4096  # goal follows present


def test_homing_offset_beyond_1024_is_ignored_in_position_mode() -> None:
    chain, port = _rig(positions=[2048, 2048])
    _ok(ph.write4ByteTxRx(port, 1, HOMING, 1000))
    assert _present(port) == 3048
    _ok(ph.write4ByteTxRx(port, 1, HOMING, 2000))
    assert _present(port) == 2048  # ignored, not clipped
    _ok(ph.write1ByteTxRx(port, 1, MODE, 4))
    assert _present(port) == 4048  # extended position mode applies it


def test_goal_pwm_powers_up_at_pwm_limit_and_caps_the_speed() -> None:
    chain, port = _rig()
    assert ph.read2ByteTxRx(port, 1, GOAL_PWM)[0] == 885
    _ok(ph.write2ByteTxRx(port, 1, 36, 500))  # PWM Limit
    _ok(ph.reboot(port, 1))
    assert ph.read2ByteTxRx(port, 1, GOAL_PWM)[0] == 500
    for sid in (1, 2):
        _ok(ph.write1ByteTxRx(port, sid, MODE, 1))  # velocity mode
        _ok(ph.write1ByteTxRx(port, sid, TORQUE, 1))
    _ok(ph.write2ByteTxRx(port, 1, GOAL_PWM, 885 // 4))  # a quarter of the output
    _ok(ph.write4ByteTxRx(port, 1, GOAL_VEL, 200))
    _ok(ph.write4ByteTxRx(port, 2, GOAL_VEL, 200))
    port.clock.sleep(0.5)
    slow = ph.read4ByteTxRx(port, 1, 128)[0]
    assert ph.read4ByteTxRx(port, 2, 128)[0] == 200
    assert slow == pytest.approx(265 / 4, abs=1)  # a quarter of the rated 265 units
    _ok(ph.write2ByteTxRx(port, 1, GOAL_PWM, 0))
    _ok(ph.write1ByteTxRx(port, 1, TORQUE, 0))
    _ok(ph.write1ByteTxRx(port, 1, MODE, 3))
    _ok(ph.write1ByteTxRx(port, 1, TORQUE, 1))
    before = _present(port)
    _ok(ph.write4ByteTxRx(port, 1, GOAL, before + 500))
    port.clock.sleep(1.0)
    assert _present(port) == before  # Goal PWM 0: no output in position mode either


def test_secondary_id_executes_silently() -> None:
    chain, port = _rig()
    for sid in (1, 2):
        _ok(ph.write1ByteTxRx(port, sid, 12, 10))  # Secondary(Shadow) ID
    port.trace.clear()
    assert ph.write1ByteTxRx(port, 10, 65, 1)[0] == COMM_RX_TIMEOUT  # no status...
    assert [chain.servo(s).value("LED") for s in (1, 2)] == [1, 1]  # ...but both executed
    assert [d for d, _ in port.trace] == ["tx"]
    assert ph.read1ByteTxRx(port, 10, 65)[1] == COMM_RX_TIMEOUT
    _ok(ph.write1ByteTxRx(port, 1, 65, 0))  # the primary ID still answers


def _instruction(port: SimPortHandler, sid: int, inst: int, params: bytes) -> list[bytes]:
    port.trace.clear()
    port.writePort(build_instruction(sid, inst, params))
    port.clock.sleep(0.01)
    return [data for d, data in port.trace if d == "rx"]


def test_control_table_backup_as_the_emanual_says() -> None:
    chain, port = _rig()
    # e-manual Protocol 2.0, "Control Table Backup", example: store on ID 1.
    store = build_instruction(1, 0x20, bytes((0x01, 0x43, 0x54, 0x52, 0x4C)))
    assert store == bytes.fromhex("FF FF FD 00 01 08 00 20 01 43 54 52 4C 16 F5")
    assert _instruction(port, 1, 0x20, b"\x02CTRL")[0][8] == ErrorCode.RESULT_FAIL  # none yet
    _ok(ph.write1ByteTxRx(port, 1, TORQUE, 1))
    assert _instruction(port, 1, 0x20, b"\x01CTRL")[0][8] == ErrorCode.RESULT_FAIL  # torque on
    _ok(ph.write1ByteTxRx(port, 1, TORQUE, 0))
    _ok(ph.write1ByteTxRx(port, 1, 9, 0))  # Return Delay Time 0, then back it up
    _ok(ph.write4ByteTxRx(port, 1, 112, 77))  # Profile Velocity (RAM, backed up too)
    port.trace.clear()
    port.writePort(store)
    port.clock.sleep(0.01)
    assert [d for d in port.trace if d[0] == "rx"] == [
        ("rx", bytes.fromhex("FF FF FD 00 01 04 00 55 00 A1 0C"))]
    assert ph.read1ByteTxRx(port, 1, 147)[0] == 1  # Backup Ready
    _ok(ph.write1ByteTxRx(port, 1, 9, 200))
    _ok(ph.reboot(port, 1))
    assert ph.read1ByteTxRx(port, 1, 147)[0] == 1  # the backup survives a reboot
    assert ph.read4ByteTxRx(port, 1, 112)[0] == 0
    replies = _instruction(port, 1, 0x20, b"\x02CTRL")
    assert len(split_packets(b"".join(replies))) == 1 and replies[0][8] == 0  # then it reboots
    assert ph.read1ByteTxRx(port, 1, 9)[0] == 0 and ph.read4ByteTxRx(port, 1, 112)[0] == 77
    assert _instruction(port, 1, 0x20, b"\x01CTRX")[0][8] == ErrorCode.DATA_RANGE
    assert _instruction(port, 1, 0x20, b"\x01CT")[0][8] == ErrorCode.DATA_LENGTH


def test_a_hand_swings_limp_joints_and_leaves_held_ones() -> None:
    hand = Hand(amplitude_rad=0.5, period_s=2.0, delay_s=1.0)
    chain, port = _rig(positions=[2048, 2048], hand=hand)
    _ok(ph.write1ByteTxRx(port, 2, TORQUE, 1))
    port.clock.sleep(0.9)
    assert _present(port, 1) == 2048  # not yet: the hand waits for the delay
    port.clock.sleep(0.6)  # a quarter swing after the delay: the top
    amplitude = round(0.5 / chain.servo(1).model.rad_per_tick)
    assert _present(port, 1) == pytest.approx(2048 + amplitude, abs=2)
    assert _present(port, 2) == 2048  # torque on: held
    seen = set()
    for _ in range(40):
        port.clock.sleep(0.05)
        seen.add(_present(port, 1))
    assert min(seen) == pytest.approx(2048 - amplitude, abs=3)
    _ok(ph.write1ByteTxRx(port, 1, TORQUE, 1))
    port.clock.sleep(3.0)
    assert _present(port, 1) == 2048  # torque on: back at its goal, and the hand lets go
    port.clock.sleep(3.0)
    assert _present(port, 1) == 2048


def test_hand_rejects_nonsense() -> None:
    with pytest.raises(ValueError, match="period_s"):
        Hand(period_s=0.0)
    with pytest.raises(ValueError, match="amplitude"):
        Hand(amplitude_rad=math.nan)


def test_factory_fresh_x_series_collide_on_a_broadcast_ping_too() -> None:
    chain = SimChain.factory_fresh(["XL430-W250", "XL430-W250"])
    port = SimPortHandler(chain)
    assert port.openPort() and port.baudrate == 57600  # X-series factory rate
    found, _ = ph.broadcastPing(port)
    assert 1 not in (found or {})  # two answers on top of each other: no clean ID 1
    assert ph.ping(port, 1)[1] != COMM_SUCCESS
    chain.disconnect(1)
    assert ph.broadcastPing(port)[0] == {1: [1060, 52]}
