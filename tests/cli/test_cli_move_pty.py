"""`armctl move` the way it runs on hardware: a real serial device (a pseudo-terminal served by
`armctl sim serve`), the wall clock, the port lock. A second armctl on that port is refused while
the first one moves, and the first one still arrives."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "xl430_3link.yaml"


@pytest.mark.skipif(not CONFIG.exists(), reason="needs the documented example config")
def test_move_over_a_served_pty_and_a_second_instance_is_refused(tmp_path, served_port,
                                                                 run_armctl):
    armctl, port = run_armctl, served_port
    log = tmp_path / "first.jsonl"
    mover = armctl("move", "-0.1", "0.15", "--config", str(CONFIG), "--port", port,
                   "--log", str(log))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and mover.poll() is None:
        if log.exists() and log.read_text().count("\n") >= 5:
            break
        time.sleep(0.05)
    second = armctl("move", "0.1", "0.1", "--config", str(CONFIG), "--port", port)
    out2, err2 = second.communicate(timeout=60)
    out1, err1 = mover.communicate(timeout=90)
    assert second.returncode == 1, out2 + err2 + f"\nfirst: {mover.returncode} " + out1 + err1
    assert "in use by another armctl" in err2
    assert mover.returncode == 0, out1 + err1
    assert "error" in out1 and "loop:" in out1
    assert os.path.getsize(log) > 0
