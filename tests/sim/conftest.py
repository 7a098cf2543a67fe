"""Shared by the pty tests: `armctl sim serve` in a process of its own."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path

import pytest

# The `sim` command group alone, as armctl.cli mounts it (other groups cannot break these tests
# nor slow their start-up).
_RUN_SIM_GROUP = """
import argparse, sys
from armctl.cli import sim
parser = argparse.ArgumentParser(prog="armctl")
sim.register(parser.add_subparsers(dest="command"))
args = parser.parse_args(sys.argv[1:])
sys.exit(args.func(args))
"""

Served = tuple[subprocess.Popen, str]


@contextmanager
def _serve(*flags: str) -> Iterator[Served]:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    proc = subprocess.Popen([sys.executable, "-c", _RUN_SIM_GROUP, "sim", "serve", *flags],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline().strip()
        assert first.startswith("serving "), first
        yield proc, first.rsplit(" ", 1)[-1]
        proc.terminate()  # SIGTERM: a clean stop, exit 0
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.fixture
def sim_serve() -> Callable[..., AbstractContextManager[Served]]:
    """``with sim_serve("--servos", "1:AX-12A") as (proc, path):`` -- the server and its pty;
    the first line (the device) is already read. At the end of the block it gets SIGTERM and
    must exit 0 (killed instead if the block failed)."""
    return _serve
