"""The hardware code path on Protocol 1.0: the SDK's serial PortHandler and Protocol1PacketHandler
on a pseudo-terminal served by simulated AX-12A and MX-28 servos (no simulated port involved)."""

from __future__ import annotations

import os
import threading

import numpy as np
import pytest

from armctl.hal.arm import connect, nominal_for
from armctl.hal.port import SerialPort
from armctl.hal.protocol1 import BulkReader, EachReader
from armctl.sim.chain import SimChain
from armctl.sim.clock import WallClock
from armctl.sim.pty_server import PtyServer

pytestmark = pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a POSIX pty")


@pytest.mark.parametrize("model, reader", [("AX-12A", EachReader), ("MX-28", BulkReader)])
def test_joint_arm_over_a_real_serial_device_on_protocol_1(config_factory, model, reader):
    config = config_factory(
        arm={"links": [{"name": n, "length": 0.1, "limits": [-2.0, 2.0]}
                       for n in ("upper", "fore", "hand")]},
        servos=[{"id": i, "model": model} for i in (1, 2, 3)],
        bus={"port": "sim", "protocol": 1.0, "latency_timer_ms": 1.0, "timeout_ms": 20.0})
    chain = SimChain.from_servos([(i, model) for i in (1, 2, 3)], clock=WallClock(), protocol=1.0)
    server = PtyServer(chain)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_s": 0.005}, daemon=True)
    thread.start()
    try:
        arm = connect(config, port=server.path, calibration=nominal_for(config), quiet=True)
        try:
            assert isinstance(arm.port, SerialPort) and isinstance(arm._present, reader)
            zero = arm.models[2].zero_tick
            chain.servo(2).set_present_ticks(zero + 100)
            np.testing.assert_allclose(arm.read_positions(),
                                       [0.0, 100 * arm.models[2].rad_per_tick, 0.0])
            arm.enable()
            assert chain.servo(2).goal_ticks == zero + 100 and chain.servo(2).torque_enabled
            arm.write_goals([0.1, 0.2, -0.1])
            arm.read_positions()  # answered after the server handled the sync write
            assert [chain.servo(i).goal_ticks for i in (1, 2, 3)] == \
                list(arm.ticks([0.1, 0.2, -0.1]))
        finally:
            arm.close(on_exit="torque_off")
        assert not chain.servo(1).torque_enabled
    finally:
        server.stop()
        thread.join(timeout=5)

