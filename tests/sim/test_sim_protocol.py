"""Protocol 2.0 framing: CRC, stuffing, the receiver, status-return rules, protocol errors."""

from __future__ import annotations

import pytest
from dynamixel_sdk import COMM_RX_TIMEOUT, COMM_SUCCESS, PacketHandler
from hypothesis import given
from hypothesis import strategies as st

from armctl.sim import SimChain, SimPortHandler
from armctl.sim.protocol import (
    BROADCAST_ID,
    ErrorCode,
    Instruction,
    PacketReceiver,
    build_instruction,
    build_status,
    crc16,
    split_packets,
    stuff,
    unstuff,
)

ph = PacketHandler(2.0)


@pytest.fixture
def rig() -> tuple[SimChain, SimPortHandler]:
    chain = SimChain.from_servos([(1, "XM430-W210"), (2, "XM430-W210")], firmware=38)
    port = SimPortHandler(chain, trace=True)
    assert port.openPort()
    return chain, port


def test_crc_matches_the_e_manual_ping_example() -> None:
    packet = bytes.fromhex("FF FF FD 00 01 03 00 01 19 4E")
    assert crc16(packet[:-2]) == 0x4E19


_HEADERISH = st.lists(st.sampled_from([0xFF, 0xFD, 0x00]), max_size=64).map(bytes)


@given(st.one_of(st.binary(max_size=64), _HEADERISH))
def test_stuffing_round_trips_and_hides_every_header(payload: bytes) -> None:
    stuffed = stuff(payload)
    assert unstuff(stuffed) == payload
    i = stuffed.find(b"\xff\xff\xfd")
    while i >= 0:
        assert stuffed[i + 3 : i + 4] == b"\xfd"  # every FF FF FD is followed by the stuffing
        i = stuffed.find(b"\xff\xff\xfd", i + 4)


@given(st.binary(max_size=40), st.integers(min_value=1, max_value=7))
def test_receiver_reassembles_packets_fed_in_pieces(params: bytes, chunk: int) -> None:
    wire = b"\x00\x13" + build_instruction(1, Instruction.WRITE, params) \
        + build_instruction(2, Instruction.PING)
    receiver = PacketReceiver()
    packets = []
    for i in range(0, len(wire), chunk):
        packets += receiver.feed(wire[i : i + chunk], now=0.0)
    assert [(p.packet_id, p.instruction, p.params, p.crc_ok) for p in packets] == [
        (1, Instruction.WRITE, params, True),
        (2, Instruction.PING, b"", True),
    ]


def test_receiver_drops_a_truncated_packet_after_a_silent_gap() -> None:
    receiver = PacketReceiver(gap_s=0.005)
    ping = build_instruction(1, Instruction.PING)
    assert receiver.feed(build_instruction(1, Instruction.READ, b"\x84\x00\x04\x00")[:9], 0.0) \
        == []
    packets = receiver.feed(ping, now=0.1)
    assert [p.instruction for p in packets] == [Instruction.PING]


def test_corrupted_instruction_gets_a_crc_error_status(rig) -> None:
    chain, _ = rig
    bad = bytearray(build_instruction(1, Instruction.READ, b"\x84\x00\x04\x00"))
    bad[-1] ^= 0xFF
    replies = chain.handle(bytes(bad))
    assert [r.data for r in replies] == [build_status(1, ErrorCode.CRC)]
    bad_broadcast = bytearray(build_instruction(BROADCAST_ID, Instruction.PING))
    bad_broadcast[-2] ^= 0x01
    assert chain.handle(bytes(bad_broadcast)) == []


def test_corrupted_write_is_not_executed(rig) -> None:
    chain, _ = rig
    bad = bytearray(build_instruction(1, Instruction.WRITE, b"\x74\x00\x00\x02\x00\x00"))
    bad[10] ^= 0x04  # a data byte
    chain.handle(bytes(bad))
    assert chain.servo(1).goal_ticks == 2048


def test_status_return_level_rules(rig) -> None:
    chain, port = rig
    assert ph.write1ByteTxRx(port, 1, 68, 1) == (COMM_SUCCESS, 0)
    assert ph.write4ByteTxRx(port, 1, 116, 100)[0] == COMM_RX_TIMEOUT  # writes: silent
    assert chain.servo(1).goal_ticks == 100  # ...but executed
    assert ph.read4ByteTxRx(port, 1, 116) == (100, COMM_SUCCESS, 0)  # reads: answered
    ph.write1ByteTxOnly(port, 1, 68, 0)
    assert ph.read4ByteTxRx(port, 1, 116)[1] == COMM_RX_TIMEOUT  # level 0: reads silent too
    assert ph.ping(port, 1) == (1030, COMM_SUCCESS, 0)  # PING is always answered


def test_unknown_instruction_is_an_instruction_error(rig) -> None:
    chain, _ = rig
    replies = chain.handle(build_instruction(1, 0x42))
    assert [r.data for r in replies] == [build_status(1, ErrorCode.INSTRUCTION)]


def test_broadcast_read_and_write_get_no_status(rig) -> None:
    chain, _ = rig
    assert chain.handle(build_instruction(BROADCAST_ID, Instruction.READ, b"\x84\x00\x04\x00")) \
        == []
    assert chain.handle(build_instruction(BROADCAST_ID, Instruction.WRITE, b"\x41\x00\x01")) \
        == []
    assert chain.servo(1).value("LED") == chain.servo(2).value("LED") == 1


def test_malformed_reads(rig) -> None:
    chain, _ = rig
    short = chain.handle(build_instruction(1, Instruction.READ, b"\x84\x00"))
    assert [r.data for r in short] == [build_status(1, ErrorCode.DATA_LENGTH)]
    past_end = chain.handle(build_instruction(1, Instruction.READ, b"\xf0\x03\x04\x00"))
    assert [r.data for r in past_end] == [build_status(1, ErrorCode.ACCESS)]


def test_ping_of_an_absent_id_times_out_in_simulated_time_only(rig) -> None:
    chain, port = rig
    before = port.clock.now()
    assert ph.ping(port, 7)[1] == COMM_RX_TIMEOUT
    waited = port.clock.now() - before
    assert 0.030 < waited < 0.040  # the SDK's 2 * 16 ms latency + 2 ms, on the sim clock


def test_status_waits_for_the_return_delay_time(rig) -> None:
    chain, port = rig
    before = port.clock.now()
    assert ph.ping(port, 1)[1] == COMM_SUCCESS
    assert port.clock.now() - before == pytest.approx(250 * 2e-6)
    assert ph.write1ByteTxRx(port, 1, 9, 0) == (COMM_SUCCESS, 0)
    before = port.clock.now()
    ph.ping(port, 1)
    assert port.clock.now() == before


def test_wire_pacing_charges_ten_bits_per_byte() -> None:
    chain = SimChain.from_servos([(1, "XL430-W250")])
    chain.servo(1).set_value("Return Delay Time", 0)
    port = SimPortHandler(chain, pace=True)
    port.openPort()
    assert ph.ping(port, 1)[1] == COMM_SUCCESS
    assert port.clock.now() == pytest.approx((10 + 14) * 10 / 1_000_000)


def test_split_packets_helper() -> None:
    a, b = build_status(1, 0), build_status(2, 0, b"\x01")
    assert split_packets(a + b) == [a, b]


_INSTRUCTIONS = st.sampled_from([int(i) for i in Instruction] + [0x00, 0x07, 0x42, 0xFF])


@given(
    st.lists(
        st.one_of(
            st.binary(max_size=30),
            st.builds(build_instruction, st.sampled_from([1, 2, 3, 7, BROADCAST_ID]),
                      _INSTRUCTIONS, st.binary(max_size=24)),
        ),
        max_size=6,
    )
)
def test_any_bytes_get_only_well_formed_status_packets(chunks: list[bytes]) -> None:
    """Garbage, truncated or nonsensical packets never crash a servo or garble its answer."""
    chain = SimChain.from_servos([(1, "XL430-W250"), (2, "XL330-M288")])
    for chunk in chunks:
        for reply in chain.handle(chunk):
            data = reply.data
            assert data[:4] == b"\xff\xff\xfd\x00" and data[7] == Instruction.STATUS
            assert len(data) == 7 + (data[5] | data[6] << 8)
            assert crc16(data[:-2]) == data[-2] | data[-1] << 8
        chain.clock.sleep(0.01)


def test_the_paced_port_counts_the_time_the_host_waited_for_the_line() -> None:
    """`SimPortHandler.bus_wait_s`: a paced instruction's own bytes and its statuses' arrival,
    in simulated seconds, as a serial port's blocked time (the loop's bus-bound cycles)."""
    from dynamixel_sdk import GroupSyncRead

    from armctl.sim import SimClock

    chain = SimChain.from_servos([(1, "XL430-W250"), (2, "XL430-W250")], clock=SimClock(),
                                 baudrate=1_000_000)
    for servo in chain.servos:
        servo.set_value("Return Delay Time", 0)
    port = SimPortHandler(chain, pace=True)
    assert port.openPort()
    group = GroupSyncRead(port, PacketHandler(2.0), 132, 4)
    for sid in (1, 2):
        group.addParam(sid)
    assert group.txRxPacket() == COMM_SUCCESS
    # a 16-byte instruction and two 15-byte statuses at 10 µs a byte
    assert port.bus_wait_s == pytest.approx((16 + 2 * 15) * 10e-6)
