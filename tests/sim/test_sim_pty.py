"""The pseudo-terminal transport: the stock SDK PortHandler on /dev/pts/K pings and reads."""

from __future__ import annotations

import os
import threading

import pytest
from dynamixel_sdk import COMM_RX_TIMEOUT, COMM_SUCCESS, GroupSyncRead, PacketHandler, PortHandler

from armctl.sim import SimChain, SimClock, WallClock
from armctl.sim.pty_server import PtyServer

pytestmark = pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a POSIX pty")
ph = PacketHandler(2.0)


def _open(path: str) -> PortHandler:
    port = PortHandler(path)
    assert port.openPort()
    assert port.setBaudRate(1_000_000)
    return port


def test_sdk_pings_and_reads_over_the_pty() -> None:
    chain = SimChain.from_servos([(1, "XL430-W250"), (2, "XL330-M288")], clock=WallClock(),
                                 positions=[1234, 3000])
    server = PtyServer(chain)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_s": 0.01}, daemon=True)
    thread.start()
    port = _open(server.path)
    try:
        assert ph.ping(port, 1) == (1060, COMM_SUCCESS, 0)
        assert ph.ping(port, 2) == (1200, COMM_SUCCESS, 0)
        assert ph.read4ByteTxRx(port, 1, 132) == (1234, COMM_SUCCESS, 0)
        group = GroupSyncRead(port, ph, 132, 4)
        group.addParam(1)
        group.addParam(2)
        assert group.txRxPacket() == COMM_SUCCESS
        assert (group.getData(1, 132, 4), group.getData(2, 132, 4)) == (1234, 3000)
    finally:
        port.closePort()
        server.stop()
        thread.join(timeout=2)
    assert not thread.is_alive()


def test_servos_only_hear_their_own_baud_rate_over_the_pty() -> None:
    chain = SimChain.from_servos([(1, "XL430-W250")], clock=WallClock(), baudrate=57600)
    server = PtyServer(chain)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_s": 0.01}, daemon=True)
    thread.start()
    port = _open(server.path)  # 1 Mbaud
    try:
        assert ph.ping(port, 1)[1] == COMM_RX_TIMEOUT
        assert port.setBaudRate(57600)
        assert ph.ping(port, 1)[:2] == (1060, COMM_SUCCESS)
    finally:
        port.closePort()
        server.stop()
        thread.join(timeout=2)


def test_pty_needs_the_wall_clock() -> None:
    with pytest.raises(ValueError, match="WallClock"):
        PtyServer(SimChain.from_servos([(1, "XL430-W250")], clock=SimClock()))


def test_cli_serve_prints_the_device_first_and_stops_on_sigterm(sim_serve) -> None:
    with sim_serve("--servos", "1:XL430-W250,7:XM430-W350") as (_, path):
        port = _open(path)
        try:
            assert ph.ping(port, 7)[:2] == (1020, COMM_SUCCESS)
            assert ph.read1ByteTxRx(port, 1, 64) == (0, COMM_SUCCESS, 0)
        finally:
            port.closePort()
