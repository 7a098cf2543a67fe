"""`PtyServer(pace=True)`: each status is handed over when its last byte would have arrived on a
wire at the client's baud rate, never before (checked through the server's timing hook)."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator

import pytest
from dynamixel_sdk import COMM_SUCCESS, GroupSyncRead, GroupSyncWrite, PacketHandler, PortHandler

from armctl.sim import SimChain, WallClock
from armctl.sim.pty_server import PtyServer

pytestmark = pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a POSIX pty")


@pytest.fixture
def paced() -> Iterator[tuple[PtyServer, PortHandler]]:
    """Three servos (at ticks 100, 200, 300, Return Delay 0) served paced at 57,600 baud, the
    server's timing hook on, and the SDK's own port on it."""
    chain = SimChain.from_servos([(1, "XL430-W250"), (2, "XL430-W250"), (3, "XL430-W250")],
                                 clock=WallClock(), positions=[100, 200, 300], baudrate=57600)
    for servo in chain.servos:
        servo.set_value("Return Delay Time", 0)
    server = PtyServer(chain, pace=True)
    server.trace = []
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_s": 0.01}, daemon=True)
    thread.start()
    port = PortHandler(server.path)
    assert port.openPort() and port.setBaudRate(57600)
    try:
        yield server, port
    finally:
        port.closePort()
        server.stop()
        thread.join(timeout=2)


def sync_read(port: PortHandler) -> GroupSyncRead:
    group = GroupSyncRead(port, PacketHandler(2.0), 132, 4)
    for sid in (1, 2, 3):
        group.addParam(sid)
    return group


def traced(server: PtyServer, statuses: int) -> tuple[list, list]:
    """The server's trace of packets read and statuses written, once ``statuses`` are in it:
    its thread notes a status just after writing it, and the client may read it first."""
    deadline = time.monotonic() + 5.0
    while sum(e[0] == "out" for e in server.trace) < statuses and time.monotonic() < deadline:
        time.sleep(0.001)
    trace = list(server.trace)
    return [e for e in trace if e[0] == "in"], [e for e in trace if e[0] == "out"]


def test_paced_statuses_follow_the_wire_and_are_never_early(paced) -> None:
    server, port = paced
    group = sync_read(port)
    assert group.txRxPacket() == COMM_SUCCESS
    assert [group.getData(sid, 132, 4) for sid in (1, 2, 3)] == [100, 200, 300]
    ins, outs = traced(server, 3)
    assert len(ins) == 1 and len(outs) == 3
    byte_s = 10 / 57600
    start = ins[0][2]
    # the 17-byte sync read instruction of 3 IDs, then three 15-byte statuses back to back
    expected = [start + (17 + 15 * k) * byte_s for k in (1, 2, 3)]
    assert [due for _, due, _ in outs] == pytest.approx(expected, abs=1e-9)
    assert all(written >= due for _, due, written in outs)


def test_a_sync_write_and_the_sync_read_after_it_share_one_half_duplex_line(paced) -> None:
    """Written back to back, the sync read waits for the sync write's bytes: the line carries
    one packet at a time, host to servos and servos to host alike (RS-485 is half duplex)."""
    server, port = paced
    write = GroupSyncWrite(port, PacketHandler(2.0), 116, 4)
    for sid in (1, 2, 3):
        write.addParam(sid, [0, 8, 0, 0])
    assert write.txPacket() == COMM_SUCCESS
    assert sync_read(port).txRxPacket() == COMM_SUCCESS
    ins, outs = traced(server, 3)
    byte_s = 10 / 57600
    # The sync write (29 bytes) starts when it is read; the sync read (17) when it is read, but
    # never before the sync write's last byte (the two may also come in one read: 46 bytes).
    start = ins[0][2]
    if len(ins) == 1:
        read_start = start + 29 * byte_s
    else:
        received, read_start = ins[1][1], ins[1][2]
        assert read_start == pytest.approx(max(received, start + 29 * byte_s), abs=1e-9)
    expected = [read_start + (17 + 15 * k) * byte_s for k in (1, 2, 3)]
    assert [due for _, due, _ in outs] == pytest.approx(expected, abs=1e-9)
    assert all(written >= due for _, due, written in outs)


def test_a_sync_write_is_acted_on_when_its_last_byte_would_have_arrived() -> None:
    """At 9,600 baud a 3-servo sync write lasts 30 ms on the wire: the servos take the new goal
    then, as real ones do, not when the server happens to read the bytes."""
    chain = SimChain.from_servos([(1, "XL430-W250"), (2, "XL430-W250"), (3, "XL430-W250")],
                                 clock=WallClock(), baudrate=9600)
    server = PtyServer(chain, pace=True)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_s": 0.01}, daemon=True)
    thread.start()
    port = PortHandler(server.path)
    assert port.openPort() and port.setBaudRate(9600)
    try:
        write = GroupSyncWrite(port, PacketHandler(2.0), 116, 4)
        for sid in (1, 2, 3):
            write.addParam(sid, [0, 12, 0, 0])  # 3072
        written = time.perf_counter()
        assert write.txPacket() == COMM_SUCCESS
        due = written + 29 * 10 / 9600
        seen = []
        while time.perf_counter() < due + 2.0 and not seen:
            with server.lock:
                if chain.servo(3).goal_ticks == 3072:
                    seen.append(time.perf_counter())
            time.sleep(0.001)
    finally:
        port.closePort()
        server.stop()
        thread.join(timeout=2)
    assert seen and seen[0] >= due


def test_the_wait_for_a_status_never_ends_before_its_last_byte_is_due() -> None:
    """The paced server sleeps most of the way and waits the last 60 µs out on the processor:
    the status still goes out no earlier than due, past deadlines at once."""
    from armctl.sim.pty_server import _sleep_until

    for ahead in (0.0, 20e-6, 100e-6, 2e-3, -1e-3):
        due = time.perf_counter() + ahead
        _sleep_until(due)
        assert time.perf_counter() >= due
