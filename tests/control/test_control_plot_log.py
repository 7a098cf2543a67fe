"""A cycle log from a real move plots to an image; other files are not mistaken for logs."""

from __future__ import annotations

import pytest

from armctl.config import default_config
from armctl.control.plot_log import is_cycle_log, plot_log
from armctl.control.session import session
from armctl.errors import InputError

pytest.importorskip("matplotlib")


def test_a_move_log_plots(tmp_path):
    log = tmp_path / "run.jsonl"
    config = default_config()
    with session(config, "sim", log_path=log) as ctl:
        ctl.set_tip_target(0.05, 0.15)
        for _ in range(60):
            ctl.cycle()
        ctl.log_event("note", text="halfway")
        for _ in range(20):
            ctl.cycle()
    assert is_cycle_log(log)
    out = tmp_path / "run.png"
    summary = plot_log(log, out)
    assert "80 cycles" in summary and "3 events" in summary  # start, note, stop
    assert out.read_bytes()[:4] == b"\x89PNG"


def test_other_files_are_not_logs(tmp_path):
    problem = tmp_path / "p.yaml"
    problem.write_text("arm:\n  links: [0.1, 0.1]\n")
    assert not is_cycle_log(problem)
    assert not is_cycle_log(tmp_path / "missing.jsonl")
    empty = tmp_path / "e.jsonl"
    empty.write_text('{"t": 0.0, "event": "plan"}\n')
    with pytest.raises(InputError, match="no control cycles"):
        plot_log(empty, tmp_path / "e.png")
