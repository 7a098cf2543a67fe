"""`armctl scan` and `armctl calibrate` on the simulated bus, end to end through main()."""

from __future__ import annotations

import io
import time
from pathlib import Path

import numpy as np
import yaml

from armctl.cli import main
from armctl.hal import arm as arm_module
from armctl.hal.calibration import load_calibration

ROOT = Path(__file__).resolve().parents[2]


def test_scan_sim_lists_the_configured_servos(capsys) -> None:
    assert main(["scan", "--port", "sim", "--config", str(ROOT / "config/xl430_3link.yaml")]) == 0
    out = capsys.readouterr().out
    assert "3 servos" in out
    rows = [line.split() for line in out.splitlines()[2:]]
    assert rows == [["1000000", str(i), "XL430-W250", "1060", "52"] for i in (1, 2, 3)]


def test_scan_several_bauds_finds_servos_only_at_theirs(capsys) -> None:
    config = str(ROOT / "config/xl330_3link.yaml")
    assert main(["scan", "--port", "sim", "--config", config, "--baud", "57600", "1000000",
                 "--baud", "4000000"]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines()[2:]]
    assert [(r[0], r[1], r[2]) for r in rows] == [("4000000", str(i), "XL330-M288")
                                                  for i in (11, 12, 13)]


def test_scan_unopenable_port_is_one_line_exit_1(capsys) -> None:
    assert main(["scan", "--port", "/dev/nonexistent-armctl"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot open /dev/nonexistent-armctl" in err


class Hand:
    """The person at the arm, scripted: answers each prompt and moves the simulated joints the
    way the prompt asks, waiting (on the port's traffic, not on time) until the calibration has
    sampled every position it was shown."""

    def __init__(self, zero: list[int], ranges: list[tuple[int, int]], answers: list[str]):
        self.zero, self.ranges, self.answers = zero, ranges, list(answers)
        self.port = None
        self.prompts: list[str] = []

    def capture(self, monkeypatch) -> None:
        real = arm_module.open_locked

        def opening(*args, **kwargs):
            self.port = real(*args, **kwargs)
            return self.port

        monkeypatch.setattr(arm_module, "open_locked", opening)

    def _show(self, sid: int, tick: int) -> None:
        self.port.chain.servo(sid).set_present_ticks(tick)
        seen = self.port.counters.rx_packets
        give_up = time.monotonic() + 30.0  # only a guard against a hang, never reached normally
        while self.port.counters.rx_packets < seen + 6:  # two whole sync reads of 3 servos
            assert time.monotonic() < give_up, "the calibration stopped sampling"
            time.sleep(0.0001)

    def readline(self) -> str:
        prompt = self.prompts[-1] if self.prompts else ""
        if "zero pose" in prompt:
            for sid, tick in zip((1, 2, 3), self.zero, strict=True):
                self.port.chain.servo(sid).set_present_ticks(tick)
        elif "safe range" in prompt:
            for sid, (lo, hi), z in zip((1, 2, 3), self.ranges, self.zero, strict=True):
                for tick in (lo, hi, z):
                    self._show(sid, tick)
        else:
            return self.answers.pop(0) + "\n"
        return "\n"

    def isatty(self) -> bool:
        return False


class PromptLog(io.StringIO):
    def __init__(self, hand: Hand) -> None:
        super().__init__()
        self.hand = hand

    def write(self, text: str) -> int:
        if text.strip():
            self.hand.prompts.append(text)
        return super().write(text)


def test_calibrate_sim_scripted_end_to_end(tmp_path: Path, monkeypatch) -> None:
    hand = Hand(zero=[2100, 1990, 2048], ranges=[(600, 3500), (700, 3400), (1200, 2900)],
                answers=["y", "n", "y"])
    hand.capture(monkeypatch)
    monkeypatch.setattr("sys.stdin", hand)
    monkeypatch.setattr("sys.stdout", PromptLog(hand))
    out = tmp_path / "calib" / "xl430.yaml"
    code = main(["calibrate", "--port", "sim", "--config", str(ROOT / "config/xl430_3link.yaml"),
                 "--out", str(out)])
    transcript = "".join(hand.prompts)
    assert code == 0, transcript
    calib = load_calibration(out)
    assert [(j.id, j.zero_tick, j.direction, j.min_tick, j.max_tick) for j in calib.joints] == [
        (1, 2100, 1, 600, 3500), (2, 1990, -1, 700, 3400), (3, 2048, 1, 1200, 2900)]
    assert "Did it turn counter-clockwise" in transcript and f"wrote {out}" in transcript
    assert not any(hand.port.chain.servo(i).torque_enabled for i in (1, 2, 3))
    data = yaml.safe_load(out.read_text())
    assert data["arm"] == "xl430_3link"
    np.testing.assert_allclose(data["joints"][1]["max_rad"], (1990 - 700) * 0.0015343553846,
                               atol=1e-5)


def test_calibrate_that_never_moved_the_joints_fails_without_writing(tmp_path: Path,
                                                                    monkeypatch, capsys) -> None:
    monkeypatch.setattr("sys.stdin", io.StringIO("\n\ny\ny\ny\n"))
    out = tmp_path / "c.yaml"
    code = main(["calibrate", "--port", "sim", "--out", str(out)])
    assert code == 1  # what the arm did, not bad input
    assert "moved only 0 ticks" in capsys.readouterr().err
    assert not out.exists()


def test_calibrate_with_input_ending_early_says_so(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.setattr("sys.stdin", io.StringIO(""))
    assert main(["calibrate", "--port", "sim", "--out", str(tmp_path / "c.yaml")]) == 2
    assert "input ended" in capsys.readouterr().err


def test_calibrate_rejects_an_answer_that_is_not_yes_or_no(tmp_path: Path, monkeypatch,
                                                           capsys) -> None:
    hand = Hand(zero=[2048] * 3, ranges=[(1000, 3000)] * 3, answers=["maybe"])
    hand.capture(monkeypatch)
    monkeypatch.setattr("sys.stdin", hand)
    log = PromptLog(hand)
    monkeypatch.setattr("sys.stdout", log)
    assert main(["calibrate", "--port", "sim", "--out", str(tmp_path / "c.yaml")]) == 2
    assert "expected y or n" in capsys.readouterr().err


def test_scan_reboot_clears_a_hardware_error(monkeypatch, capsys) -> None:
    from armctl.hal import port as port_module
    from armctl.sim.faults import HW_OVERLOAD

    opened = []
    real = port_module.open_port

    def opening(*args, **kwargs):
        port = real(*args, **kwargs)
        port.chain.servo(2).raise_hardware_error(HW_OVERLOAD)
        opened.append(port)
        return port

    monkeypatch.setattr(port_module, "open_port", opening)
    assert main(["scan", "--port", "sim", "--reboot", "2"]) == 0
    assert "rebooted servo ID 2" in capsys.readouterr().out
    assert opened[0].chain.servo(2).hardware_error == 0


def test_scan_exits_1_naming_a_configured_servo_that_did_not_answer(monkeypatch, capsys) -> None:
    from armctl.hal import port as port_module

    real = port_module.open_locked

    def without_3(*args, **kwargs):
        kwargs["servos"] = [s for s in kwargs["servos"] if s[0] != 3]
        return real(*args, **kwargs)

    monkeypatch.setattr(port_module, "open_locked", without_3)
    assert main(["scan", "--port", "sim"]) == 1
    out, err = capsys.readouterr()
    assert "2 servos" in out
    assert "expects servo ID 3, which did not answer" in err and err.count("\n") == 1
