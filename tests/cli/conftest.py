"""A served pty for the tests that run armctl the way it runs on hardware."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "xl430_3link.yaml"
CLI = "import sys; from armctl.cli import main; sys.exit(main(sys.argv[1:]))"


def armctl(*argv: str) -> subprocess.Popen:
    """`armctl ARGV...` as a child process, its output piped."""
    return subprocess.Popen([sys.executable, "-c", CLI, *argv], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


@pytest.fixture
def run_armctl():
    """`armctl` (the function above), for test modules (conftest is not importable)."""
    return armctl


# Python's start and armctl's imports take seconds on a loaded box: a second command started
# "while the first one moves" could start after the move was over. A primed one has done all
# that and runs at once when it is told (`proc.communicate(input="\n")`).
PRIMED = ("import sys; from armctl.cli import main; import armctl.control.session, "
          "armctl.kinematics.targets, armctl.hal.discovery; print('primed', flush=True); "
          "sys.stdin.readline(); sys.exit(main(sys.argv[1:]))")


def primed(*argv: str) -> subprocess.Popen:
    """`armctl ARGV...` as a child process, imported and waiting for a line on its stdin."""
    proc = subprocess.Popen([sys.executable, "-c", PRIMED, *argv], cwd=ROOT, text=True,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    line = proc.stdout.readline() if proc.stdout else ""
    if line != "primed\n":
        proc.kill()
        _, err = proc.communicate()
        raise AssertionError(line + err)
    return proc


@pytest.fixture
def primed_armctl():
    """`primed` (above) for test modules."""
    return primed


@pytest.fixture
def pty_config(tmp_path: Path) -> Path:
    """The example config (config/xl430_3link.yaml) for a served pty: its calibration by absolute
    path, and 500 ms of slack on each status (`bus.timeout_ms`). `armctl sim serve` is a Python
    process on the same box: loaded by a parallel test run it answers when the scheduler lets it,
    later than any servo would, and the example's 34 ms status timeout lost a read 4 times in a
    row (the move ended in a CommError). What these tests check does not depend on the slack."""
    text = CONFIG.read_text()
    assert "timeout_ms: 2.0" in text and "../calib/xl430_3link.yaml" in text
    text = text.replace("timeout_ms: 2.0", "timeout_ms: 500.0").replace(
        "../calib/xl430_3link.yaml", str(ROOT / "calib" / "xl430_3link.yaml"))
    path = tmp_path / "xl430_3link.yaml"
    path.write_text(text)
    return path


@pytest.fixture
def served_port() -> Iterator[str]:
    """The pty of an `armctl sim serve` of the example config's servos, for the test's life."""
    server = armctl("sim", "serve", "--config", str(ROOT / "config" / "xl430_3link.yaml"))
    try:
        first = server.stdout.readline() if server.stdout else ""
        match = re.search(r"(/dev/pts/\d+)", first)
        assert match, first + (server.stderr.read() if server.stderr else "")
        yield match[1]
    finally:
        server.send_signal(signal.SIGINT)
        try:
            server.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            server.kill()
            server.communicate()
