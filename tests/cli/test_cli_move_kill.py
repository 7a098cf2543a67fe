"""kill -9 and SIGHUP of `armctl move` on a real serial device (a pty served by `armctl sim
serve`): the kernel releases the port lock with the process, no worker outlives it, and the next
command on the port runs at once; SIGHUP (an SSH session dropping) ends through the exit policy
with a stop record."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from armctl.control.log import read_log

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "xl430_3link.yaml"
CLI = "import sys; from armctl.cli import main; sys.exit(main(sys.argv[1:]))"


def wait_for_cycles(proc: subprocess.Popen, log: Path, lines: int) -> None:
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and proc.poll() is None:
        if log.exists() and log.read_text().count("\n") >= lines:
            return
        time.sleep(0.05)
    raise AssertionError(f"no {lines} log lines: {proc.poll()} {log.exists()}")


def moving(armctl, config: Path, port: str, target: tuple[str, str], log: Path,
           lines: int) -> subprocess.Popen:
    """`armctl move` to `target` on `port`, once its log has `lines` lines."""
    mover = armctl("move", *target, "--config", str(config), "--port", port, "--log", str(log))
    wait_for_cycles(mover, log, lines)
    return mover


def children_of(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry.name))
    return out


@pytest.fixture
def config(tmp_path) -> Path:
    """The example config with more slack on each status (timeout_ms): on a box loaded by a
    parallel test run the pty server's thread can answer later than a real servo would."""
    text = CONFIG.read_text().replace("timeout_ms: 2.0", "timeout_ms: 100.0").replace(
        "../calib/xl430_3link.yaml", str(ROOT / "calib" / "xl430_3link.yaml"))
    path = tmp_path / "xl430_3link.yaml"
    path.write_text(text)
    return path


@pytest.mark.skipif(not CONFIG.exists() or not Path("/proc").is_dir(),
                    reason="needs the example config and /proc")
def test_after_kill_9_the_next_move_on_the_port_runs_at_once(served_port, config, tmp_path,
                                                            run_armctl):
    log = tmp_path / "killed.jsonl"
    # A target behind a post: the move plans, so the planner's worker is running.
    mover = moving(run_armctl, config, served_port, ("0.05", "0.15"), log, 30)
    workers = children_of(mover.pid)
    mover.send_signal(signal.SIGKILL)
    mover.communicate(timeout=10)
    deadline = time.monotonic() + 5
    while any(Path(f"/proc/{w}").exists() for w in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [w for w in workers if Path(f"/proc/{w}").exists()]  # nothing left behind
    assert all("cycle" in r or "event" in r for r in read_log(log))  # no torn line either
    again = run_armctl("move", "0.15", "0.0", "--config", str(config), "--port", served_port)
    out, err = again.communicate(timeout=120)
    assert again.returncode == 0, out + err
    assert "in use" not in err


@pytest.mark.skipif(not CONFIG.exists(), reason="needs the example config")
@pytest.mark.parametrize(("on_exit", "done"), [("hold", "holding"), ("torque_off", "torque off")])
def test_sighup_during_a_move_applies_on_exit_and_writes_the_stop_record(
        served_port, config, tmp_path, run_armctl, on_exit, done):
    config.write_text(config.read_text().replace("on_exit: hold", f"on_exit: {on_exit}"))
    log = tmp_path / "hup.jsonl"
    mover = moving(run_armctl, config, served_port, ("-0.1", "0.15"), log, 20)
    sent = time.monotonic()
    mover.send_signal(signal.SIGHUP)
    out, err = mover.communicate(timeout=10)
    assert time.monotonic() - sent < 2.0
    assert mover.returncode == 1, out + err
    assert "stopped by SIGHUP" in err and "Traceback" not in err
    last = list(read_log(log))[-1]
    assert last["event"] == "stop" and last["reason"] == "stopped by SIGHUP"
    assert last["on_exit"] == on_exit and last["done"] == done


@pytest.mark.skipif(not CONFIG.exists(), reason="needs the example config")
def test_scan_and_calibrate_during_a_move_are_refused_and_the_move_completes(served_port, config,
                                                                           tmp_path, run_armctl):
    # A long move (around a post, about 8 s): the others start while it runs.
    mover = moving(run_armctl, config, served_port, ("-0.1", "0.15"), tmp_path / "move.jsonl",
                   10)
    for argv in (("scan",), ("calibrate", "--out", str(tmp_path / "cal.yaml"))):
        other = run_armctl(*argv, "--config", str(config), "--port", served_port)
        out, err = other.communicate(timeout=60)
        assert other.returncode == 1, out + err
        assert "in use by another armctl" in err and err.count("\n") == 1
        assert mover.poll() is None  # still moving: it was refused, not simply after it
    out, err = mover.communicate(timeout=120)
    assert mover.returncode == 0, out + err
    assert not (tmp_path / "cal.yaml").exists()


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_a_signal_during_calibrate_ends_it_with_one_line(tmp_path, signum):
    """calibrate takes the same shutdown path: torque off, one line, no traceback."""
    proc = subprocess.Popen([sys.executable, "-c", CLI, "calibrate", "--port", "sim", "--out",
                             str(tmp_path / "cal.yaml")], cwd=ROOT, text=True,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    assert proc.stdout is not None
    seen = ""
    while "zero pose" not in seen:
        seen += proc.stdout.read(1)
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == (130 if signum == signal.SIGINT else 1), out + err
    assert "Traceback" not in err and err.count("\n") == 1, err
    assert not (tmp_path / "cal.yaml").exists()
