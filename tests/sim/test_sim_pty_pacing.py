"""`PtyServer(pace=True)`: each status is handed over when its last byte would have arrived on a
wire at the client's baud rate, never before (checked through the server's timing hook)."""

from __future__ import annotations

import os
import threading

import pytest
from dynamixel_sdk import COMM_SUCCESS, GroupSyncRead, PacketHandler, PortHandler

from armctl.sim import SimChain, WallClock
from armctl.sim.pty_server import PtyServer

pytestmark = pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a POSIX pty")


def test_paced_statuses_follow_the_wire_and_are_never_early() -> None:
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
    ph = PacketHandler(2.0)
    try:
        group = GroupSyncRead(port, ph, 132, 4)
        for sid in (1, 2, 3):
            group.addParam(sid)
        assert group.txRxPacket() == COMM_SUCCESS
        assert [group.getData(sid, 132, 4) for sid in (1, 2, 3)] == [100, 200, 300]
    finally:
        port.closePort()
        server.stop()
        thread.join(timeout=2)
    ins = [e for e in server.trace if e[0] == "in"]
    outs = [e for e in server.trace if e[0] == "out"]
    assert len(ins) == 1 and len(outs) == 3
    byte_s = 10 / 57600
    start = ins[0][2]
    # the 17-byte sync read instruction of 3 IDs, then three 15-byte statuses back to back
    expected = [start + (17 + 15 * k) * byte_s for k in (1, 2, 3)]
    assert [due for _, due, _ in outs] == pytest.approx(expected, abs=1e-9)
    assert all(written >= due for _, due, written in outs)
