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
CLI = "import sys; from armctl.cli import main; sys.exit(main(sys.argv[1:]))"


def armctl(*argv: str) -> subprocess.Popen:
    """`armctl ARGV...` as a child process, its output piped."""
    return subprocess.Popen([sys.executable, "-c", CLI, *argv], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


@pytest.fixture
def run_armctl():
    """`armctl` (the function above), for test modules (conftest is not importable)."""
    return armctl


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
