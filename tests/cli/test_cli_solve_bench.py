"""`armctl bench ik` runs end to end and reports every method on every arm (no timing asserted)."""

from __future__ import annotations

import json

import pytest

from armctl.bench.ik import LINK_COUNTS
from armctl.cli import main
from armctl.kinematics.settings import METHODS


def test_bench_ik_json_has_a_row_per_arm_and_method(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "ik", "--json", "--targets", "2", "--batch", "20"]) == 0
    report = json.loads(capsys.readouterr().out)
    rows = {(r["links"], r["method"]) for r in report["single"]}
    assert rows == {(n, m) for n in LINK_COUNTS for m in METHODS}
    for r in report["single"]:
        if r["method"] == "dls":
            assert r["reached_pct"] == 100.0 and r["unreachable_ok_pct"] == 100.0
    assert [b["links"] for b in report["batch"]] == list(LINK_COUNTS)
    assert all(b["reached_pct"] == 100.0 and b["solves_per_s"] > 0 for b in report["batch"])
    assert [p["links"] for p in report["peers"]] == list(LINK_COUNTS)
    assert [b["links"] for b in report["numpy_batch"]] == [3, 6]
    assert all(b["armctl_reached_pct"] == 100.0 for b in report["numpy_batch"])
    assert report["constraint_step"]["links"] == 8 and report["constraint_step"]["calls"] >= 50


def test_bench_ik_rejects_empty_runs(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "ik", "--targets", "0"]) == 2
    assert "at least 1" in capsys.readouterr().err
