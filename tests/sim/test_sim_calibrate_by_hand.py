"""`armctl calibrate --port sim` end to end, as a newcomer runs it: the simulated bus's scripted
hand moves the limp joints while the prompt waits, so the procedure completes."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml


def _read_until(proc: subprocess.Popen, text: str, seen: bytearray,
                timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    assert proc.stdout is not None
    while text.encode() not in seen:
        assert time.monotonic() < deadline, f"no {text!r} in {seen.decode(errors='replace')!r}"
        chunk = os.read(proc.stdout.fileno(), 4096)
        assert chunk, f"armctl ended before {text!r}: {seen.decode(errors='replace')!r}"
        seen += chunk
    del seen[: seen.index(text.encode()) + len(text)]


@pytest.mark.slow  # a whole armctl process and 1.5 s of "moving the joints": about 6 s
def test_calibrate_on_the_simulated_bus_completes(tmp_path: Path) -> None:
    out = tmp_path / "calib.yaml"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    proc = subprocess.Popen([sys.executable, "-m", "armctl.cli", "calibrate", "--port", "sim",
                             "--out", str(out)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env, bufsize=0)
    seen = bytearray()
    try:
        assert proc.stdin is not None
        _read_until(proc, "press Enter.", seen)  # the zero pose: the servos start there
        proc.stdin.write(b"\n")
        _read_until(proc, "then press Enter.", seen)  # the range: the hand is at work
        time.sleep(1.5)
        proc.stdin.write(b"\n")
        for _ in range(3):
            _read_until(proc, "[y/n]", seen)
            proc.stdin.write(b"y\n")
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, stderr.decode()
    joints = yaml.safe_load(out.read_text())["joints"]
    assert len(joints) == 3
    for joint in joints:
        assert joint["min_tick"] < joint["zero_tick"] < joint["max_tick"]
        assert joint["max_rad"] - joint["min_rad"] >= 0.2
