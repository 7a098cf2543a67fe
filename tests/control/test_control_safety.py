"""The safety policy on its own: exit states, stop signals, range checks, target refusal, port
lock."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

from armctl.control.safety import StopSignals, check_in_range, ending, target_breach
from armctl.errors import CommError, HardwareError, SafetyStop
from armctl.hal.port import PortLock
from armctl.kinematics.obstacles import Circle, HalfPlane, Segment


class RecordingJoints:
    """Just enough of a joint arm to see what the exit policy did."""

    def __init__(self, fail_read: bool = False) -> None:
        self.q = np.array([0.1, 0.2, 0.3])
        self.goals: list[np.ndarray] = []
        self.disabled = False
        self.watchdog_s: float | None = 0.1
        self.fail_read = fail_read

    def read_positions(self) -> np.ndarray:
        if self.fail_read:
            raise CommError("servo 2 did not answer")
        return self.q

    def write_goals(self, q: np.ndarray) -> np.ndarray:
        self.goals.append(np.array(q))
        return q

    def disable(self) -> None:
        self.disabled = True

    def disarm_watchdog(self) -> None:
        self.watchdog_s = None


def test_hold_on_exception_writes_present_as_goal_and_reraises():
    joints = RecordingJoints()
    with pytest.raises(RuntimeError, match="boom"), ending(joints, "hold"):
        raise RuntimeError("boom")
    np.testing.assert_array_equal(joints.goals[-1], joints.q)
    assert not joints.disabled
    assert joints.watchdog_s is None


def test_torque_off_on_ctrl_c():
    joints = RecordingJoints()
    with pytest.raises(KeyboardInterrupt), ending(joints, "torque_off"):
        raise KeyboardInterrupt
    assert joints.disabled


def test_dead_bus_does_not_hide_the_original_error():
    joints = RecordingJoints(fail_read=True)
    messages: list[str] = []
    with pytest.raises(CommError, match="servo 2"), ending(joints, "hold", report=messages.append):
        joints.read_positions()
    assert "could not reach" in messages[0] and "keep their last goals" in messages[0]
    assert not joints.disabled  # the healthy servos keep holding their last goals


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_stop_signals_unwind_through_the_exit_policy_and_name_the_reason(signum):
    joints = RecordingJoints()
    ends: list[tuple[str, str]] = []
    name = signal.Signals(signum).name
    with pytest.raises(SafetyStop, match=name), \
            ending(joints, "torque_off", on_end=lambda *end: ends.append(end)):
        os.kill(os.getpid(), signum)
        signal.sigtimedwait([], 0)  # let the handler run
    assert joints.disabled
    assert ends == [(f"stopped by {name}", "torque off")]
    assert signal.getsignal(signum) is signal.SIG_DFL


def test_a_second_ctrl_c_while_settling_is_ignored():
    """The first Ctrl-C unwinds; one more while the arm is being settled must neither cut the
    settling short nor raise from inside it."""
    class Impatient(RecordingJoints):
        def read_positions(self) -> np.ndarray:
            os.kill(os.getpid(), signal.SIGINT)  # the user presses Ctrl-C again
            signal.sigtimedwait([], 0)
            return self.q

    joints = Impatient()
    ends: list[tuple[str, str]] = []
    with pytest.raises(KeyboardInterrupt), \
            ending(joints, "hold", on_end=lambda *end: ends.append(end)):
        os.kill(os.getpid(), signal.SIGINT)
        signal.sigtimedwait([], 0)
    np.testing.assert_array_equal(joints.goals[-1], joints.q)  # it still settled: holding
    assert ends == [("interrupted (SIGINT)", "holding")]


def test_a_normal_finish_is_reported_as_done():
    ends: list[tuple[str, str]] = []
    with ending(RecordingJoints(), "hold", on_end=lambda *end: ends.append(end)) as signals:
        assert isinstance(signals, StopSignals)
    assert ends == [("done", "holding")]


def test_joint_outside_range_is_named():
    lower, upper = np.full(3, -1.0), np.full(3, 1.0)
    check_in_range(np.array([0.0, 1.01, -1.0]), lower, upper, ("a", "b", "c"))
    with pytest.raises(SafetyStop, match="joint 'b' at 68.8°"):
        check_in_range(np.array([0.0, 1.2, 0.0]), lower, upper, ("a", "b", "c"))


def test_target_in_or_near_an_obstacle_is_refused():
    obstacles = (Circle((0.1, 0.0), 0.02), HalfPlane((0.0, -0.05), (0.0, 1.0)),
                 Segment((0.2, -0.1), (0.2, 0.1), 0.005))
    assert target_breach((0.0, 0.1), obstacles, 0.01) is None
    assert "obstacle 0" in target_breach((0.1, 0.025), obstacles, 0.01)
    assert "obstacle 1" in target_breach((0.0, -0.06), obstacles, 0.01)
    assert "obstacle 2" in target_breach((0.19, 0.0), obstacles, 0.01)


def test_second_lock_on_the_same_port_is_refused(tmp_path):
    port = tmp_path / "ttyUSB0"
    port.touch()
    with PortLock(str(port), tmp_path):
        with pytest.raises(HardwareError, match=f"another armctl \\(pid {os.getpid()}\\)"):
            PortLock(str(port), tmp_path)
        # A symlink to the same device is the same port.
        link = tmp_path / "arm"
        link.symlink_to(port)
        with pytest.raises(HardwareError):
            PortLock(str(link), tmp_path)
    with PortLock(str(port), tmp_path):  # released: free again
        pass


def test_sim_port_needs_no_lock(tmp_path):
    with PortLock("sim", tmp_path), PortLock("sim", tmp_path):
        pass
