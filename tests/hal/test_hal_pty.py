"""The hardware code path: the SDK's own serial PortHandler on a pseudo-terminal served by the
simulated chain (`armctl sim serve` in a thread), so no simulated port is involved at all."""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator
from dataclasses import replace

import numpy as np
import pytest

from armctl.config import default_config
from armctl.errors import CommError
from armctl.hal.arm import JointArm, connect, nominal_for
from armctl.hal.port import SerialPort
from armctl.sim.chain import SimChain
from armctl.sim.clock import WallClock
from armctl.sim.pty_server import PtyServer

pytestmark = pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a POSIX pty")


@pytest.fixture
def served() -> Iterator[tuple[PtyServer, SimChain]]:
    chain = SimChain.from_servos([(1, "XL430-W250"), (2, "XL430-W250"), (3, "XL430-W250")],
                                 clock=WallClock())
    server = PtyServer(chain)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_s": 0.005}, daemon=True)
    thread.start()
    yield server, chain
    server.stop()
    thread.join(timeout=5)


# The pty is answered by a Python thread of this very process: on a loaded machine its answer
# waits for the scheduler and the GIL, tens to hundreds of ms, not for a USB adapter's latency
# timer. With the default arm's 1 ms timing (a 4 ms status timeout) a ping was lost 4 times in
# a row and connecting failed under load; the slack below covers the scheduler, and what the
# tests check (bytes on a real serial device, a CommError when it goes away) does not depend on it.
PTY_TIMEOUT_MS = 500.0


def open_arm(server: PtyServer) -> JointArm:
    config = default_config()
    config = replace(config, bus=replace(config.bus, timeout_ms=PTY_TIMEOUT_MS))
    return connect(config, port=server.path, calibration=nominal_for(config))


def test_joint_arm_over_a_real_serial_device(served) -> None:
    server, chain = served
    arm = open_arm(server)
    try:
        assert isinstance(arm.port, SerialPort)
        chain.servo(2).set_present_ticks(2048 + 200)
        q = arm.read_positions()
        np.testing.assert_allclose(q, [0.0, 200 * arm.models[2].rad_per_tick, 0.0])
        arm.enable()
        arm.read_positions()
        assert chain.servo(2).goal_ticks == 2048 + 200 and chain.servo(2).torque_enabled
        arm.write_goals([0.1, 0.2, -0.1])
        arm.read_positions()  # answered after the server handled the (status-less) sync write
        assert [chain.servo(i).goal_ticks for i in (1, 2, 3)] == list(arm.ticks([0.1, 0.2, -0.1]))
    finally:
        arm.close(on_exit="torque_off")
    assert not chain.servo(1).torque_enabled


def test_a_device_that_disappears_is_a_comm_error_not_a_traceback(served) -> None:
    server, _ = served
    arm = open_arm(server)
    try:
        server.stop()
        server.close()  # the adapter is unplugged: the pty's other end is gone
        with pytest.raises(CommError):
            for _ in range(20):
                arm.read_positions()
    finally:
        arm.close(on_exit="hold")
