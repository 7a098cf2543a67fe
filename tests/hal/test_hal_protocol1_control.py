"""The controller on simulated AX-12A servos (config/ax12a_3link.yaml): the same fault behaviour
as on Protocol 2.0 — a fault stops within one cycle with one line naming the servo, the exit
policy still runs, and the CLI exits 1."""

from __future__ import annotations

import io
from dataclasses import replace

import numpy as np
import pytest

from armctl.cli import main
from armctl.config import load_config
from armctl.control.session import session
from armctl.errors import CommError, HardwareError
from armctl.sim.faults import HW_OVERLOAD, Faults

AX12A = "config/ax12a_3link.yaml"


@pytest.fixture
def config():
    return replace(load_config(AX12A), obstacles=())


def test_a_move_completes_under_five_percent_dropped_status(config):
    with session(config, "sim") as ctl:
        ctl.joints.port.chain.set_faults(Faults(drop_status=0.05, seed=3))
        ctl.set_tip_target(0.05, 0.2)
        for _ in range(300):
            ctl.cycle()
        assert ctl.joints.bus.retried > 5
        q = ctl.joints.read_positions()
    assert np.all(np.isfinite(q))


@pytest.mark.parametrize("on_exit", ["hold", "torque_off"])
def test_a_hardware_error_stops_the_next_cycle_and_the_exit_runs(config, on_exit):
    cfg = replace(config, control=replace(config.control, on_exit=on_exit))
    with pytest.raises(HardwareError) as err, session(cfg, "sim") as ctl:
        chain = ctl.joints.port.chain
        ctl.set_tip_target(0.05, 0.2)
        for _ in range(5):
            ctl.cycle()
        chain.set_faults(Faults(hardware_errors={2: HW_OVERLOAD}))
        ctl.cycle()
        pytest.fail("the cycle after the fault did not stop")
    message = str(err.value)
    assert message.startswith("servo ID 2 (joint 'fore') reports a hardware error: overload")
    assert "\n" not in message
    healthy = [chain.servo(1), chain.servo(3)]
    assert all(s.torque_enabled == (on_exit == "hold") for s in healthy)


def test_an_unplugged_bus_stops_the_next_cycle_naming_a_servo(config):
    with pytest.raises(CommError, match=r"servo ID 1 \(joint 'upper'\) did not answer"), \
            session(config, "sim") as ctl:
        ctl.set_tip_target(0.05, 0.2)
        ctl.cycle()
        ctl.joints.port.chain.set_faults(Faults(bus_unplugged=True))
        ctl.cycle()
        pytest.fail("the cycle after the unplug did not stop")


def test_cli_move_and_home_on_simulated_ax12a(capsys):
    assert main(["move", "0.12", "0.15", "--config", AX12A]) == 0
    assert main(["home", "--config", AX12A]) == 0
    out = capsys.readouterr().out
    assert "move (0.1200, 0.1500): tip (0.1" in out and "home [" in out


def test_cli_a_servo_fault_during_a_move_exits_1_with_one_line(monkeypatch, capsys):
    from armctl.hal import protocol1

    real_read = protocol1.EachReader._fetch
    calls = {"n": 0}

    def failing_fetch(self, what):
        calls["n"] += 1
        if calls["n"] == 20:  # mid-move: servo 3 starts overheating
            self.bus.port.chain.set_faults(Faults(hardware_errors={3: 0x04}))
        return real_read(self, what)

    monkeypatch.setattr(protocol1.EachReader, "_fetch", failing_fetch)
    monkeypatch.setattr("sys.stdin", io.StringIO(""))
    assert main(["move", "0.12", "0.15", "--config", AX12A]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("armctl move: servo ID 3 (joint 'hand') reports a hardware error: "
                          "overheating")
    assert "\n" not in err


def test_teleop_on_simulated_ax12a_keeps_goals_in_range_and_shows_status(config):
    from armctl.bench.control import goal_tick_range, press_random_keys
    from armctl.control.teleop import Teleop, render

    with session(config, "sim") as ctl:
        teleop = Teleop(ctl, config.home(), status=ctl.joints.status)
        lo, hi = goal_tick_range(ctl)
        goals = []
        press_random_keys(teleop, 300, seed=4,
                          on_cycle=lambda cyc: goals.append(ctl.joints.last_goal_ticks))
        assert all(np.all(lo <= g) and np.all(g <= hi) for g in goals if g is not None)
        screen = "\n".join(render(teleop, 110, 32))
        assert "25°C 12.0V load   +0% ok" in screen  # each AX-12A's status, decoded
        teleop.press("q")
        assert teleop.state.quit
