"""`SerialPort.readPort` waits for a status in select(), not by spinning a core, and still
returns what the SDK's read returns, no later than the bytes arrive nor before the timeout."""

from __future__ import annotations

import os
import select
import threading
import time
import tty
from collections.abc import Iterator

import pytest

from armctl.hal.port import SerialPort

pytestmark = pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a POSIX pty")


@pytest.fixture
def pty_port() -> Iterator[tuple[SerialPort, int]]:
    master, slave = os.openpty()
    tty.setraw(slave)
    port = SerialPort(os.ttyname(slave))
    port.baudrate = 1_000_000
    assert port.openPort()
    yield port, master
    port.closePort()
    os.close(master)
    os.close(slave)


def test_a_status_that_arrives_later_is_read_without_a_busy_core(pty_port) -> None:
    port, master = pty_port
    port.setPacketTimeoutMillis(2000)
    timer = threading.Timer(0.1, os.write, (master, b"\xff\xff\xfd\x00"))
    timer.start()
    cpu = time.thread_time()
    data = port.readPort(4)
    cpu = time.thread_time() - cpu
    timer.join()
    assert data == b"\xff\xff\xfd\x00"
    assert cpu < 0.05  # spinning on a timeout-0 read for 0.1 s would burn about 0.1 s


def test_nothing_arriving_gives_nothing_once_the_status_timeout_ran_out(pty_port) -> None:
    port, _ = pty_port
    port.setPacketTimeoutMillis(50)
    t0 = time.monotonic()
    assert port.readPort(11) == b""
    assert time.monotonic() - t0 >= 0.045  # waited out the timeout, in one call
    assert port.readPort(11) == b""  # and after it, a plain non-blocking read


def test_bytes_already_there_and_empty_reads_do_not_wait(pty_port) -> None:
    port, master = pty_port
    port.setPacketTimeoutMillis(10_000)
    os.write(master, b"\x01\x02\x03")
    time.sleep(0.05)  # let the pty deliver them
    t0 = time.monotonic()
    assert port.readPort(2) == b"\x01\x02"
    assert port.readPort(0) == b""  # the SDK asks for 0 or fewer bytes after a short length
    assert port.readPort(-3) == b""
    assert port.readPort(5) == b"\x03"
    assert time.monotonic() - t0 < 5.0


def test_the_time_waited_for_a_status_is_counted_for_the_loop(pty_port) -> None:
    port, master = pty_port
    port.setPacketTimeoutMillis(2000)
    before = port.bus_wait_s
    timer = threading.Timer(0.1, os.write, (master, b"\xff\xff\xfd\x00"))
    timer.start()
    assert port.readPort(4) == b"\xff\xff\xfd\x00"
    timer.join()
    # what tells a bus-bound cycle from a late host (armctl.control.rate)
    assert port.bus_wait_s - before >= 0.09


def test_clearing_the_port_discards_what_came_in_and_nothing_that_comes_after(pty_port) -> None:
    port, master = pty_port
    os.write(master, b"stale bytes")
    time.sleep(0.05)  # let the pty deliver them
    port.clearPort()
    port.clearPort()  # nothing waiting: a no-op
    os.write(master, b"\x01\x02")
    port.setPacketTimeoutMillis(2000)
    assert port.readPort(16) == b"\x01\x02"


def test_a_write_sends_the_whole_packet_at_once(pty_port) -> None:
    port, master = pty_port
    packet = list(range(29))  # the SDK passes its packet as a list of ints
    assert port.writePort(packet) == 29
    got = b""
    deadline = time.monotonic() + 2
    while len(got) < 29 and time.monotonic() < deadline:
        if select.select([master], [], [], 0.1)[0]:
            got += os.read(master, 64)
    assert got == bytes(range(29))


@pytest.mark.parametrize(("awake", "slept"), [(False, [20e-6]), (True, [])])
def test_a_realtime_write_to_a_pty_hands_it_over_unless_the_cores_are_kept_awake(
        pty_port, monkeypatch, awake, slept) -> None:
    # a real-time loop sleeps 20 µs after a pty write so the kernel worker that delivers the
    # bytes gets its processor; with the cores kept awake the worker starts on an idle one
    import armctl.hal.port as hal_port

    port, master = pty_port
    sleeps: list[float] = []
    monkeypatch.setattr(hal_port, "realtime_thread", lambda: True)
    monkeypatch.setattr(hal_port, "cores_awake", lambda: awake)
    monkeypatch.setattr(hal_port.time, "sleep", sleeps.append)
    assert port.writePort(list(range(10))) == 10
    assert sleeps == slept
