"""Less common servo features a host may rely on: modes, homing offset, indirection, layering."""

from __future__ import annotations

import ast
from pathlib import Path

from dynamixel_sdk import COMM_RX_TIMEOUT, COMM_SUCCESS, PacketHandler

from armctl.sim import SimChain, SimPortHandler
from armctl.sim.protocol import ErrorCode

ph = PacketHandler(2.0)


def _rig(**kwargs) -> tuple[SimChain, SimPortHandler]:
    chain = SimChain.from_servos([(1, "XL430-W250")], positions=[1000], **kwargs)
    port = SimPortHandler(chain)
    port.openPort()
    return chain, port


def _u32(value: int) -> int:
    return value & 0xFFFFFFFF


def test_velocity_mode_turns_at_the_goal_velocity() -> None:
    chain, port = _rig()
    assert ph.write1ByteTxRx(port, 1, 11, 1) == (COMM_SUCCESS, 0)  # velocity control
    assert ph.write1ByteTxRx(port, 1, 64, 1) == (COMM_SUCCESS, 0)
    started = port.clock.now()  # the write below takes effect when it arrives
    assert ph.write4ByteTxRx(port, 1, 104, _u32(-100)) == (COMM_SUCCESS, 0)
    port.clock.sleep(1.0)
    velocity, _, _ = ph.read4ByteTxRx(port, 1, 128)
    assert velocity == _u32(-100)
    model = chain.servo(1).model
    ticks_per_s = 100 * model.velocity_rad_s_per_unit / model.rad_per_tick
    elapsed = port.clock.now() - started
    assert chain.servo(1).present_ticks == round(1000 - ticks_per_s * elapsed)


def test_extended_position_mode_goes_past_one_turn() -> None:
    chain, port = _rig()
    assert ph.write1ByteTxRx(port, 1, 11, 4) == (COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, 64, 1) == (COMM_SUCCESS, 0)
    assert ph.write4ByteTxRx(port, 1, 116, 10000) == (COMM_SUCCESS, 0)  # beyond 4095
    port.clock.sleep(5.0)
    assert ph.read4ByteTxRx(port, 1, 132) == (10000, COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, 64, 0) == (COMM_SUCCESS, 0)
    assert ph.clearMultiTurn(port, 1) == (COMM_SUCCESS, 0)
    assert ph.read4ByteTxRx(port, 1, 132) == (10000 % 4096, COMM_SUCCESS, 0)


def test_clear_while_moving_is_result_fail() -> None:
    chain, port = _rig()
    ph.write1ByteTxRx(port, 1, 64, 1)
    ph.write4ByteTxRx(port, 1, 116, 3000)
    port.clock.sleep(0.05)
    assert ph.clearMultiTurn(port, 1) == (COMM_SUCCESS, ErrorCode.RESULT_FAIL)


def test_homing_offset_shifts_present_and_goal() -> None:
    chain, port = _rig()
    assert ph.write4ByteTxRx(port, 1, 20, 100) == (COMM_SUCCESS, 0)
    assert ph.read4ByteTxRx(port, 1, 132) == (1100, COMM_SUCCESS, 0)
    ph.write4ByteTxRx(port, 1, 116, 1100)
    ph.write1ByteTxRx(port, 1, 64, 1)
    port.clock.sleep(0.5)
    assert ph.read4ByteTxRx(port, 1, 132) == (1100, COMM_SUCCESS, 0)  # it stays put


def test_indirect_address_maps_present_position() -> None:
    chain, port = _rig()
    for k in range(4):  # Indirect Address 1..4 -> Present Position 132..135
        assert ph.write2ByteTxRx(port, 1, 168 + 2 * k, 132 + k) == (COMM_SUCCESS, 0)
    assert ph.read4ByteTxRx(port, 1, 224) == (1000, COMM_SUCCESS, 0)


def test_rebooting_servo_is_deaf_for_its_boot_time() -> None:
    chain, port = _rig(reboot_time_s=0.5)
    assert ph.reboot(port, 1) == (COMM_SUCCESS, 0)
    assert ph.ping(port, 1)[1] == COMM_RX_TIMEOUT
    port.clock.sleep(0.5)
    assert ph.ping(port, 1)[1] == COMM_SUCCESS


def test_sim_imports_no_other_layer() -> None:
    """docs/architecture.md: the simulator knows nothing of kinematics, the HAL or the loop."""
    root = Path(__file__).resolve().parents[2] / "armctl"
    files = [*sorted((root / "sim").glob("*.py")), root / "servo_models.py"]
    forbidden = ("armctl.kinematics", "armctl.hal", "armctl.control")
    offenders = []
    for path in files:
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            offenders += [f"{path.name}: {n}" for n in names if n.startswith(forbidden)]
    assert len(files) > 5 and offenders == []


def test_time_based_profile_takes_the_profile_velocity_in_ms() -> None:
    chain, port = _rig()
    assert ph.write1ByteTxRx(port, 1, 10, 0x04) == (COMM_SUCCESS, 0)  # Drive Mode: time-based
    assert ph.write4ByteTxRx(port, 1, 112, 1500) == (COMM_SUCCESS, 0)  # whole move: 1.5 s
    assert ph.write4ByteTxRx(port, 1, 108, 300) == (COMM_SUCCESS, 0)  # each ramp: 0.3 s
    assert ph.write1ByteTxRx(port, 1, 64, 1) == (COMM_SUCCESS, 0)
    started = port.clock.now()
    assert ph.write4ByteTxRx(port, 1, 116, 3000) == (COMM_SUCCESS, 0)
    port.clock.sleep(0.75 - (port.clock.now() - started))
    assert chain.servo(1).present_ticks == 2000  # halfway at half time (symmetric trapezoid)
    port.clock.sleep(1.49 - (port.clock.now() - started))
    assert chain.servo(1).value("Moving") == 1  # still braking
    port.clock.sleep(0.02)
    assert chain.servo(1).value("Moving") == 0
    assert chain.servo(1).present_ticks == 3000


def test_indirect_write_reaches_torque_enable() -> None:
    chain, port = _rig()
    assert ph.write2ByteTxRx(port, 1, 168, 64) == (COMM_SUCCESS, 0)  # Indirect Address 1 -> 64
    assert ph.write1ByteTxRx(port, 1, 224, 1) == (COMM_SUCCESS, 0)
    assert chain.servo(1).torque_enabled
    # Indirect addresses reach RAM only (64..661): the EEPROM's ID cannot be a target.
    assert ph.write2ByteTxRx(port, 1, 170, 7) == (COMM_SUCCESS, ErrorCode.DATA_RANGE)
