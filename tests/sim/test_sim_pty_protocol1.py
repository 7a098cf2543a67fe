"""Protocol 1.0 over the pseudo-terminal: a client written without the SDK, the SDK itself at
the servos' own baud rate, factory-fresh servos plugged in one at a time, and paced bytes."""

from __future__ import annotations

import os
import statistics
import threading
import time
from contextlib import contextmanager

import pytest
import serial
from dynamixel_sdk import COMM_RX_TIMEOUT, COMM_SUCCESS, PacketHandler, PortHandler

from armctl.sim import SimChain, WallClock
from armctl.sim.pty_server import PtyServer

pytestmark = pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a POSIX pty")


class TinyProtocol1Client:
    """A Protocol 1.0 host from the e-manual's packet description alone (no SDK, no armctl)."""

    def __init__(self, path: str, baudrate: int) -> None:
        self.line = serial.Serial(path, baudrate, timeout=0.2)

    def close(self) -> None:
        self.line.close()

    def transact(self, sid: int, instruction: int, params: bytes = b"") -> tuple[int, bytes]:
        body = bytes((sid, len(params) + 2, instruction)) + params
        self.line.reset_input_buffer()
        self.line.write(b"\xff\xff" + body + bytes((~sum(body) & 0xFF,)))
        head = self.line.read(4)
        if len(head) < 4:
            raise TimeoutError(f"no status from ID {sid}")
        assert head[:2] == b"\xff\xff" and head[2] == sid, head.hex()
        rest = self.line.read(head[3])
        assert ~sum(head[2:] + rest[:-1]) & 0xFF == rest[-1], "status checksum"
        return rest[0], rest[1:-1]  # error byte, parameters

    def ping(self, sid: int) -> int:
        return self.transact(sid, 0x01)[0]

    def read(self, sid: int, address: int, length: int) -> int:
        error, data = self.transact(sid, 0x02, bytes((address, length)))
        assert error == 0, error
        return int.from_bytes(data, "little")

    def write(self, sid: int, address: int, value: int, length: int) -> int:
        return self.transact(sid, 0x03, bytes((address,)) + value.to_bytes(length, "little"))[0]


def _retry(call, *args, tries: int = 3):
    """A wall-clock pty on a loaded machine can miss the SDK's 34 ms timeout now and then;
    an answer that should come is asked for up to ``tries`` times."""
    for _ in range(tries - 1):
        result = call(*args)
        if result[-2] == COMM_SUCCESS:  # (..., comm result, error)
            return result
    return call(*args)


@contextmanager
def _served(chain: SimChain, pace: bool = False):
    server = PtyServer(chain, pace=pace)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_s": 0.01}, daemon=True)
    thread.start()
    try:
        yield server
    finally:
        server.stop()
        thread.join(timeout=2)


def test_a_client_without_the_sdk_pings_reads_and_writes() -> None:
    chain = SimChain.from_servos([(1, "AX-12A"), (2, "AX-18A")], clock=WallClock(),
                                 positions=[300, 700])
    with _served(chain) as server:
        client = TinyProtocol1Client(server.path, 1_000_000)
        try:
            assert client.ping(1) == 0 and client.ping(2) == 0
            assert client.read(2, 0, 2) == 18  # Model Number of the AX-18A
            assert client.read(1, 36, 2) == 300
            assert client.write(1, 24, 1, 1) == 0
            assert client.write(1, 30, 400, 2) == 0
            assert client.write(1, 30, 1500, 2) == 0x02  # angle limit error bit
            time.sleep(0.5)
            assert client.read(1, 36, 2) == 400
            with pytest.raises(TimeoutError):
                client.ping(3)
        finally:
            client.close()


def test_the_sdk_hears_protocol1_servos_only_at_their_baud_rate() -> None:
    ph = PacketHandler(1.0)
    chain = SimChain.from_servos([(1, "MX-28-P1")], clock=WallClock(), baudrate=57600)
    with _served(chain) as server:
        port = PortHandler(server.path)
        assert port.openPort() and port.setBaudRate(1_000_000)
        try:
            assert ph.ping(port, 1)[1] == COMM_RX_TIMEOUT
            assert port.setBaudRate(57600)
            assert _retry(ph.ping, port, 1) == (29, COMM_SUCCESS, 0)
        finally:
            port.closePort()


def test_paced_bytes_take_their_wire_time(sim_serve) -> None:
    """At 9600 baud a 40-byte read is 8 + 46 bytes of 10 bits plus the 500 us return delay:
    at least 56.7 ms on a wire, and on `sim serve --pace` too (unpaced: a few ms)."""
    ph = PacketHandler(1.0)
    wire_s = (8 + 46) * 10 / 9600 + 500e-6
    with sim_serve("--pace", "--servos", "1:AX-12A", "--baud", "9600") as (_, path):
        port = PortHandler(path)
        assert port.openPort() and port.setBaudRate(9600)
        try:
            samples = []
            for _ in range(15):  # a loaded machine can miss the SDK's 82 ms timeout: skip those
                start = time.perf_counter()
                data, result, _ = ph.readTxRx(port, 1, 0, 40)
                if result == COMM_SUCCESS:
                    samples.append(time.perf_counter() - start)
                    assert data[0] == 12  # Model Number 12
                if len(samples) == 5:
                    break
        finally:
            port.closePort()
    assert len(samples) == 5 and statistics.median(samples) >= wire_s


def test_cli_factory_fresh_servos_are_set_up_one_at_a_time(sim_serve) -> None:
    """`sim serve --factory-fresh --commands`: three AX-12A at ID 1 collide until only one is
    plugged in; each gets its ID, as `armctl setup` would do it."""
    ph = PacketHandler(1.0)
    with sim_serve("--factory-fresh", "--commands",
                    "--servos", "1:AX-12A,2:AX-12A,3:AX-12A") as (proc, path):
        assert proc.stdin is not None and proc.stderr is not None
        proc.stderr.readline()  # the banner
        port = PortHandler(path)
        assert port.openPort() and port.setBaudRate(1_000_000)  # AX factory rate
        try:
            assert ph.ping(port, 1)[1] != COMM_SUCCESS  # three answers at once
            for place in (1, 2, 3):
                proc.stdin.write(f"only {place}\n")
                proc.stdin.flush()
                assert proc.stderr.readline().strip() == f"plugged in: {place}"
                assert _retry(ph.ping, port, 1) == (12, COMM_SUCCESS, 0)
                assert _retry(ph.write1ByteTxRx, port, 1, 3, place + 10) == (COMM_SUCCESS, 0)
            proc.stdin.write("all\n")
            proc.stdin.flush()
            assert proc.stderr.readline().strip() == "plugged in: 1, 2, 3"
            assert [_retry(ph.ping, port, i)[:2] for i in (11, 12, 13)] \
                == [(12, COMM_SUCCESS)] * 3
            assert ph.ping(port, 1)[1] == COMM_RX_TIMEOUT
        finally:
            port.closePort()
