"""`armctl move`, `home` and `demo` end to end on the packaged arm (simulated servos): what is
printed, the exit code, and the files left behind."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

from armctl.cli import main
from armctl.control.log import read_log

CLI = "import sys; from armctl.cli import main; sys.exit(main(sys.argv[1:]))"


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_move_reached_prints_tip_and_error(capsys, tmp_path):
    log = tmp_path / "m.jsonl"
    code, out, err = run(capsys, "move", "0.05", "0.15", "--log", str(log))
    assert code == 0, err
    m = re.search(r"tip \((-?[\d.]+), (-?[\d.]+)\) m, error ([\d.]+) mm", out)
    assert m, out
    assert abs(float(m[1]) - 0.05) < 1e-3 and abs(float(m[2]) - 0.15) < 1e-3
    assert float(m[3]) <= 1.0
    assert re.search(r"loop: 100\.0 Hz achieved, worst cycle [\d.]+ ms \(host\), 0 overruns", out)
    assert any("cycle" in r for r in read_log(log))


def test_move_with_an_orientation_reports_mm_and_mrad_apart(capsys, tmp_path):
    """The README's example: the tip's position error in mm and the hand's angle error in mrad,
    each judged against its own tolerance (it once ended 'stalled 1.2 mm' with the tip 0.12 mm
    away: the 1.2 was milliradians)."""
    log = tmp_path / "o.jsonl"
    code, out, err = run(capsys, "move", "0.12", "0.10", "--orientation", "30", "--log", str(log))
    assert code == 0, err
    m = re.search(r"error ([\d.]+) mm, orientation error ([\d.]+) mrad", out)
    assert m, out
    assert float(m[1]) <= 1.0 and float(m[2]) <= 1.0  # control.tolerance, orientation_tolerance
    last = [r for r in read_log(log) if "cycle" in r][-1]
    assert last["error"] <= 1e-3 and last["orientation_error"] <= 1e-3


def test_move_out_of_reach_exits_1_with_the_reason(capsys):
    code, out, err = run(capsys, "move", "0.5", "0.0")
    assert code == 1
    assert "not reached: out of reach" in err
    assert err.count("\n") == 1


def test_move_into_an_obstacle_is_refused(capsys):
    code, out, err = run(capsys, "move", "0.16", "0.06")  # the centre of the first post
    assert code == 1
    assert "refused" in err and "obstacle" in err
    assert "Traceback" not in err


def test_move_bad_input_exits_2(capsys, tmp_path):
    code, _, err = run(capsys, "move", "nan", "0.1")
    assert code == 2 and "finite" in err
    code, _, err = run(capsys, "move", "0.1", "0.1", "--config", str(tmp_path / "none.yaml"))
    assert code == 2 and "no such file" in err


def test_home_reaches_the_configured_pose(capsys, tmp_path):
    import math

    from armctl.config import default_config

    log = tmp_path / "home.jsonl"
    code, out, err = run(capsys, "home", "--log", str(log))
    assert code == 0, err
    home = default_config().home()
    assert out.startswith("home [" + ", ".join(f"{math.degrees(a):.1f}" for a in home) + "]°")
    last = [r for r in read_log(log) if "cycle" in r][-1]
    assert max(abs(a - b) for a, b in zip(last["present"], home, strict=True)) < 0.02


def test_teleop_without_a_terminal_says_so(capsys):
    code, _, err = run(capsys, "teleop")
    assert code == 2 and "needs an interactive terminal" in err


def test_demo_tours_and_saves_the_picture(capsys, tmp_path):
    png = tmp_path / "demo.png"
    code, out, err = run(capsys, "demo", "--out", str(png))
    assert code == 0, out + err
    lines = [line for line in out.splitlines() if re.match(r"\s*\d+/\d+ target", line)]
    assert len(lines) >= 8
    for line in lines:
        assert "reached" in line and "clearance" in line and "cycles" in line and "ticks [" in line
    assert "waypoints reached" in out
    # The picture ends with the arm back home, and so does the text.
    assert re.search(r"^back home \[[-\d, ]+\]°: reached, error [\d.]+ mm", out, re.M), out
    assert png.stat().st_size > 10_000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_sigterm_mid_move_ends_holding_with_one_line(tmp_path):
    log = tmp_path / "term.jsonl"
    proc = subprocess.Popen(
        [sys.executable, "-c", CLI,
         "move", "-0.1", "0.15", "--realtime",
         "--log", str(log)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        cwd=Path(__file__).resolve().parents[2], env={**os.environ, "PYTHONUNBUFFERED": "1"})
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if log.exists() and log.read_text().count("\n") >= 21:  # the start record, 20 cycles
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()  # mid-move: the move takes ~9 s
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    assert "stopped by SIGTERM" in err and "Traceback" not in err, out + err
    records = list(read_log(log))  # every line complete
    assert len([r for r in records if "cycle" in r]) >= 20
    assert records[-1]["event"] == "stop" and "SIGTERM" in records[-1]["reason"], (
        records[-1], out + err)


def test_second_instance_on_the_same_port_is_refused(capsys, tmp_path):
    from armctl.control.safety import PortLock

    device = tmp_path / "ttyUSB9"
    device.touch()
    with PortLock(str(device)):  # the first controller on that port
        code, _, err = run(capsys, "move", "0.1", "0.1", "--port", str(device), "--config",
                           str(Path(__file__).parents[2] / "config" / "xl430_3link.yaml"))
    assert code == 1
    assert "in use by another armctl" in err and err.count("\n") == 1
