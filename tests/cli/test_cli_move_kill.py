"""kill -9 and SIGHUP of `armctl move` on a real serial device (a pty served by `armctl sim
serve`): the kernel releases the port lock with the process, no worker outlives it, and the next
command on the port runs at once; SIGHUP (an SSH session dropping) ends through the exit policy
with a stop record."""

from __future__ import annotations

import re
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


def armctl(*argv: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", CLI, *argv], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def wait_for_cycles(proc: subprocess.Popen, log: Path, lines: int) -> None:
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and proc.poll() is None:
        if log.exists() and log.read_text().count("\n") >= lines:
            return
        time.sleep(0.05)
    raise AssertionError(f"no {lines} log lines: {proc.poll()} {log.exists()}")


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
def served_port():
    server = armctl("sim", "serve", "--config", str(CONFIG))
    try:
        first = server.stdout.readline()
        match = re.search(r"(/dev/pts/\d+)", first)
        assert match, first + server.stderr.read()
        yield match[1]
    finally:
        server.send_signal(signal.SIGINT)
        try:
            server.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            server.kill()
            server.communicate()


@pytest.mark.skipif(not CONFIG.exists() or not Path("/proc").is_dir(),
                    reason="needs the example config and /proc")
def test_after_kill_9_the_next_move_on_the_port_runs_at_once(served_port, tmp_path):
    log = tmp_path / "killed.jsonl"
    # A target behind a post: the move plans, so the planner's worker is running.
    mover = armctl("move", "0.05", "0.15", "--config", str(CONFIG), "--port", served_port,
                   "--log", str(log))
    wait_for_cycles(mover, log, 30)
    workers = children_of(mover.pid)
    mover.send_signal(signal.SIGKILL)
    mover.communicate(timeout=10)
    deadline = time.monotonic() + 5
    while any(Path(f"/proc/{w}").exists() for w in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [w for w in workers if Path(f"/proc/{w}").exists()]  # nothing left behind
    assert all("cycle" in r or "event" in r for r in read_log(log))  # no torn line either
    again = armctl("move", "0.15", "0.0", "--config", str(CONFIG), "--port", served_port)
    out, err = again.communicate(timeout=120)
    assert again.returncode == 0, out + err
    assert "in use" not in err


@pytest.mark.skipif(not CONFIG.exists(), reason="needs the example config")
def test_sighup_during_a_move_holds_and_writes_the_stop_record(served_port, tmp_path):
    log = tmp_path / "hup.jsonl"
    mover = armctl("move", "-0.1", "0.15", "--config", str(CONFIG), "--port", served_port,
                   "--log", str(log))
    wait_for_cycles(mover, log, 20)
    sent = time.monotonic()
    mover.send_signal(signal.SIGHUP)
    out, err = mover.communicate(timeout=10)
    assert time.monotonic() - sent < 2.0
    assert mover.returncode == 1, out + err
    assert "stopped by SIGHUP" in err and "Traceback" not in err
    last = list(read_log(log))[-1]
    assert last["event"] == "stop" and last["reason"] == "stopped by SIGHUP"
    assert last["done"] == "holding"
