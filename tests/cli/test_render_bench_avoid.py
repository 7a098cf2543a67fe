"""`armctl bench avoid --json` end to end on a handful of scenes (slow: it solves ~40 scenes)."""

from __future__ import annotations

import json

import pytest

from armctl.cli import main


@pytest.mark.slow
def test_bench_avoid_reports_every_mode_and_class(capsys):
    assert main(["bench", "avoid", "--json", "--scale", "0.02", "--modes", "constraint",
                 "none"]) == 0
    report = json.loads(capsys.readouterr().out)
    constraint = report["modes"]["constraint"]
    generated = {"open", "squeeze", "trap", "impossible", "tree", "held", "moving"}
    # the held-out classes (armctl.bench.heldout) run in the constraint mode unless named
    assert set(constraint) == generated | {"heldout-tree", "heldout-impossible"}
    assert set(report["modes"]["none"]) == generated
    assert constraint["held"]["drift_ok"] == 1.0
    assert all(row["collide"] == 0.0 for row in constraint.values())
    assert report["modes"]["none"]["squeeze"]["collide"] == 1.0
    assert report["constraint_iteration"]["links"] == 8
