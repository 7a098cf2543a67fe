"""The bus layer: register decoding, error names, timeouts from settings, and the bench's count."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from armctl.bench.bus import protocol_minimum_bytes, run
from armctl.errors import CommError, HardwareError
from armctl.hal.bus import Bus, decode_hardware_error, to_bytes, to_signed
from armctl.hal.port import adapter_latency_ms, open_port
from armctl.servo_models import model_by_name
from armctl.sim.faults import HW_ELECTRICAL_SHOCK, HW_INPUT_VOLTAGE, HW_MOTOR_ENCODER, Faults

XL430 = model_by_name("XL430-W250")


def test_hardware_error_bits_decode_to_names() -> None:
    assert decode_hardware_error(0) == ()
    assert decode_hardware_error(HW_INPUT_VOLTAGE | HW_MOTOR_ENCODER | HW_ELECTRICAL_SHOCK) == (
        "input voltage", "motor encoder", "electrical shock")
    assert decode_hardware_error(0x41) == ("input voltage", "unknown bits 0x40")


def test_signed_registers() -> None:
    assert to_signed(0xFFFFFFFF, 4) == -1 and to_signed(2048, 4) == 2048
    assert to_bytes(-1, 2) == [0xFF, 0xFF] and to_bytes(0x12345678, 4) == [0x78, 0x56, 0x34, 0x12]


def sim_bus(latency_ms: float = 1.0, retries: int = 3, **faults) -> Bus:
    port = open_port("sim", latency_timer_ms=latency_ms, timeout_ms=2.0,
                     servos=[(1, "XL430-W250"), (2, "XL430-W250")])
    port.chain.set_faults(Faults(**faults))
    return Bus(port, retries=retries, labels={1: "joint 'a'", 2: "joint 'b'"})


def test_status_timeout_uses_the_configured_latency_not_the_sdks_16_ms() -> None:
    for latency, expected_ms in ((16.0, 34.0), (1.0, 4.0)):
        bus = sim_bus(latency, retries=0, unplugged=frozenset({2}))
        t0 = bus.port.clock.now()
        with pytest.raises(CommError):
            bus.ping(2)
        waited_ms = (bus.port.clock.now() - t0) * 1000
        assert expected_ms < waited_ms < expected_ms + 0.5  # + the packet's wire time


def test_a_persistent_loss_is_retried_then_named() -> None:
    bus = sim_bus(retries=2, unplugged=frozenset({2}))
    with pytest.raises(CommError, match=r"servo ID 2 \(joint 'b'\) did not answer a ping after 3 "
                                        r"tries \(no status\); check its cable"):
        bus.ping(2)
    assert bus.ping(1).model_number == XL430.number


def test_corrupt_statuses_are_retried() -> None:
    bus = sim_bus(corrupt_status=0.05, seed=3)
    reader = bus.sync_reader(XL430.item("Present Position"), (1, 2))
    for _ in range(200):
        assert reader.read(signed=True) == [XL430.zero_tick, XL430.zero_tick]
    assert bus.retried > 0


def test_a_refused_write_names_the_servo_and_the_reason() -> None:
    bus = sim_bus()
    bus.write(1, XL430.item("Torque Enable"), 1)
    with pytest.raises(HardwareError, match=r"servo ID 1 \(joint 'a'\) refused a write: access"):
        bus.write(1, XL430.item("Max Position Limit"), 3000)  # EEPROM with torque on


def test_hardware_error_injected_by_the_bus_fault_is_reported_on_any_status() -> None:
    bus = sim_bus(hardware_errors={2: HW_MOTOR_ENCODER})
    with pytest.raises(HardwareError, match="servo ID 2 .* motor encoder"):
        bus.read(2, XL430.item("Present Position"))


def test_adapter_latency_is_read_from_sysfs(tmp_path: Path) -> None:
    (tmp_path / "ttyUSB7").mkdir()
    (tmp_path / "ttyUSB7" / "latency_timer").write_text("16\n")
    assert adapter_latency_ms("/dev/ttyUSB7", sysfs=tmp_path) == 16.0
    assert adapter_latency_ms("/dev/ttyS0", sysfs=tmp_path) is None


def test_bench_counts_the_protocol_minimum_per_cycle() -> None:
    assert protocol_minimum_bytes(3, fast=False) == 91  # 2 instructions + 3 statuses
    assert protocol_minimum_bytes(3) == 78
    result = run(3, cycles=20)
    assert result.bytes_per_cycle == result.protocol_minimum == 78
    assert result.packets_per_cycle == 3  # 2 instructions + the fast read's one status
    assert round(result.max_cycles_per_s["1M"]) == 1282
    assert round(result.max_cycles_per_s["4M"]) == 5128


def test_a_closed_port_is_a_comm_error_for_reads_and_writes() -> None:
    bus = sim_bus()
    reader = bus.sync_reader(XL430.item("Present Position"), (1, 2))
    writer = bus.sync_writer(XL430.item("Goal Position"), (1, 2))
    bus.port.closePort()
    with pytest.raises(CommError, match="servo ID 1"):
        reader.read()
    with pytest.raises(CommError, match="sync write of 2 servos failed"):
        writer.write([2048, 2048])


@pytest.mark.skipif(sys.platform == "win32", reason="termios is POSIX")
def test_a_terminal_error_from_a_vanished_adapter_is_a_comm_error(monkeypatch) -> None:
    """pyserial's flush of a pty/USB device whose other end is gone raises termios.error, which
    is no OSError: it must still become the one-line CommError, not a traceback."""
    import termios

    bus = sim_bus()
    reader = bus.sync_reader(XL430.item("Present Position"), (1, 2))

    def gone() -> None:
        raise termios.error(5, "Input/output error")

    monkeypatch.setattr(bus.port, "clearPort", gone)
    with pytest.raises(CommError, match="lost the port .*Input/output error"):
        reader.read()


def test_scan_finds_every_expected_servo_through_lost_statuses() -> None:
    """A lost status must not hide a servo: the broadcast ping is repeated while one of the
    expected IDs is missing, then those are pinged alone."""
    for seed in range(20):
        bus = sim_bus(drop_status=0.3, seed=seed)
        assert [p.id for p in bus.scan(expected=(1, 2))] == [1, 2], seed


def test_scan_without_expectations_is_one_broadcast_ping() -> None:
    bus = sim_bus(unplugged=frozenset({2}))
    assert [p.id for p in bus.scan(expected=())] == [1]
    assert [p.id for p in bus.scan(expected=(1, 2))] == [1]  # 2 never answers: not made up


def test_a_fast_status_with_byte_stuffing_reads_the_positions_it_carries() -> None:
    # Below zero (multi-turn, Extended Position Control Mode) Present Position is .. FF FF on
    # the wire; where the CRC byte after it is FD, the servo stuffs an FD after the FF FF FD
    # (e-manual "byte stuffing"), which the SDK's fast read does not undo: the reader must, or
    # it reads the wrong bytes. -2210 is the first such position of servo 1 next to servo 2.
    bus = sim_bus()
    chain = bus.port.chain
    reader = bus.sync_reader(XL430.item("Present Position"), (1, 2), fast=True)
    handle = chain.handle
    wire: list[bytes] = []

    def recorded(data: bytes, baudrate: int | None = None):
        replies = handle(data, baudrate)
        wire.extend(r.data for r in replies)
        return replies

    chain.handle = recorded
    chain.servo(1).set_value("Operating Mode", 4)
    retried = bus.retried
    for ticks in (-2209, -2210):
        chain.servo(1).set_present_ticks(ticks)
        chain.servo(2).set_present_ticks(2048)
        wire.clear()
        assert reader.read(signed=True) == [ticks, 2048]
    assert b"\xff\xff\xfd\xfd" in wire[0][7:]  # the last one was stuffed
    assert bus.retried == retried  # read from the fast status itself, not servo by servo
