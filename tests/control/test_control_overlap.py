"""The cycle computes its command while the sync read's statuses travel, and nothing that made
the read-first cycle safe is lost: the statuses are still checked before the command is written,
and a cycle that fails in between leaves no status on the port for the next exchange."""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Iterator, Sequence
from dataclasses import replace

import numpy as np
import pytest
from dynamixel_sdk import INST_FAST_SYNC_READ, INST_SYNC_WRITE

from armctl.config import default_config
from armctl.control.limits import MotionLimits
from armctl.control.loop import Controller, make_solver
from armctl.errors import HardwareError
from armctl.hal.arm import JointArm, connect, nominal_for
from armctl.kinematics.targets import Target
from armctl.sim.chain import SimChain
from armctl.sim.clock import WallClock
from armctl.sim.faults import HW_OVERHEATING, Faults
from armctl.sim.pty_server import PtyServer

INSTRUCTION = 7  # index of a Protocol 2.0 packet's instruction byte


class Recorder:
    """What happened on the port and in the IK, in order."""

    def __init__(self, port) -> None:
        self.events: list[str] = []
        write, read = port.writePort, port.readPort

        def recorded_write(packet) -> int:
            self.events.append(f"tx {bytes(packet)[INSTRUCTION]:#04x}")
            return write(packet)

        def recorded_read(length: int) -> bytes:
            data = read(length)
            if data:
                self.events.append("rx")
            return data

        port.writePort, port.readPort = recorded_write, recorded_read


@contextlib.contextmanager
def controller(joints: JointArm, config) -> Iterator[tuple[Controller, Recorder]]:
    """A controller on `joints` whose IK steps and port traffic are recorded; torque off after.
    """
    solve = make_solver(config.arm, (), config.control.solver_settings())
    recorder = Recorder(joints.port)

    def recorded_solve(q: np.ndarray, targets: Sequence[Target]) -> np.ndarray:
        recorder.events.append("ik")
        return solve(q, targets)

    ctl = Controller(joints, config.arm, (), config.control.solver_settings(),
                     MotionLimits.of(config.arm.n, 1.5, 8.0), 100.0, solver=recorded_solve,
                     watchdog_s=None)
    try:
        yield ctl, recorder
    finally:
        ctl.close()
        joints.close(on_exit="torque_off")


@pytest.fixture
def arm_and_solver() -> Iterator[tuple[Controller, Recorder]]:
    config = replace(default_config(), obstacles=())
    with controller(connect(config, "sim", quiet=True), config) as running:
        yield running


@pytest.fixture
def on_a_pty() -> Iterator[tuple[Controller, SimChain]]:
    """The controller on the SDK's serial port, a pty answered by the simulated chain, paced at
    57,600 baud: a sync read's three statuses are on the wire for ~8 ms after the instruction,
    as on a real bus, so they are still coming when an exchange right after it starts (the
    SDK's transmit discards only the bytes that have already arrived). 500 ms of status
    timeout: the server is a thread of this process (see tests/hal/test_hal_pty.py)."""
    if not hasattr(os, "openpty"):
        pytest.skip("needs a POSIX pty")
    chain = SimChain.from_servos([(1, "XL430-W250"), (2, "XL430-W250"), (3, "XL430-W250")],
                                 clock=WallClock(), baudrate=57600)
    server = PtyServer(chain, pace=True)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_s": 0.005}, daemon=True)
    thread.start()
    config = replace(default_config(), obstacles=())
    config = replace(config, bus=replace(config.bus, baudrate=57600, timeout_ms=500.0))
    try:
        with controller(connect(config, port=server.path, calibration=nominal_for(config)),
                        config) as (ctl, _):
            yield ctl, chain
    finally:
        server.stop()
        thread.join(timeout=5)


def test_the_command_is_computed_between_the_sync_read_and_its_statuses(arm_and_solver):
    ctl, rec = arm_and_solver
    ctl.enable_torque()
    ctl.set_tip_target(0.05, 0.2)
    for _ in range(3):
        rec.events.clear()
        ctl.cycle()
        # the instruction out, the IK while the statuses travel, the statuses in, the goals out
        first_rx = rec.events.index("rx")
        assert rec.events[0] == f"tx {INST_FAST_SYNC_READ:#04x}"  # the sim's servos speak it
        assert rec.events[1:first_rx] == ["ik"]
        assert set(rec.events[first_rx:-1]) == {"rx"}
        assert rec.events[-1] == f"tx {INST_SYNC_WRITE:#04x}"


def test_an_alert_in_the_statuses_stops_the_write_of_that_very_cycle(arm_and_solver):
    ctl, rec = arm_and_solver
    ctl.enable_torque()
    ctl.set_tip_target(0.05, 0.2)
    for _ in range(5):
        ctl.cycle()
    ctl.joints.port.chain.set_faults(Faults(hardware_errors={2: HW_OVERHEATING}))
    rec.events.clear()
    with pytest.raises(HardwareError, match="overheating"):
        ctl.cycle()
    # The command was computed, but never written: no sync write after the alerting statuses.
    assert "ik" in rec.events
    assert f"tx {INST_SYNC_WRITE:#04x}" not in rec.events


def test_a_cycle_that_fails_while_computing_leaves_no_status_for_the_next_exchange(on_a_pty):
    ctl, chain = on_a_pty
    ctl.enable_torque()
    ctl.set_tip_target(0.05, 0.2)
    ctl.cycle()

    def broken(q: np.ndarray, targets: Sequence[Target]) -> np.ndarray:
        raise RuntimeError("a bug in a solver")

    ctl._solver = broken
    with pytest.raises(RuntimeError, match="a bug in a solver"):
        ctl.cycle()
    # The exit path's own exchanges get their own statuses: a one-byte READ of Torque Enable
    # answers 1, not the first byte of a Present Position left over from the failed cycle.
    joints = ctl.joints
    torque = joints.models[joints.ids[0]].item("Torque Enable")
    assert joints.bus.read(joints.ids[0], torque) == 1
    assert list(joints.read_ticks()) == [chain.servo(i).present_ticks for i in joints.ids]


@pytest.mark.parametrize(("hold", "late_as"), [("asleep", "stalled"), ("computing", "overruns")])
def test_a_cycle_kept_off_the_processor_is_stalled_and_a_slow_one_an_overrun(on_a_pty, hold,
                                                                             late_as):
    # 100 Hz: an IK that holds the loop 40 ms makes the cycle ~30 ms late, longer than its
    # statuses took (~9 ms at 57,600 baud). Asleep (the thread off the processor, as when
    # another thread or a virtual machine's host has it) that is a stall; computing for all
    # of it, the host's own work made it late.
    import time

    ctl, _ = on_a_pty
    ctl.enable_torque()
    ctl.set_tip_target(0.05, 0.2)
    ctl.cycle()
    solve = ctl._solver

    def held(q: np.ndarray, targets: Sequence[Target]) -> np.ndarray:
        if hold == "asleep":
            time.sleep(0.04)
        else:
            end = time.thread_time() + 0.04
            while time.thread_time() < end:
                pass
        return solve(q, targets)

    ctl._solver = held
    before = ctl.stats()
    for _ in range(3):
        ctl.cycle()
    after = ctl.stats()
    counts = {name: getattr(after, name) - getattr(before, name)
              for name in ("stalled", "overruns", "bus_bound")}
    assert counts == {"stalled": 0, "overruns": 0, "bus_bound": 0, late_as: 3}
    if hold == "asleep":
        assert ctl.last.timing.off_cpu_s >= 0.035
