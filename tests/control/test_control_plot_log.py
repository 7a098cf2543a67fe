"""A cycle log from a real move plots to an image that explains itself (limits, margin, events,
units); CSV logs plot like JSON lines; other files are not mistaken for logs."""

from __future__ import annotations

import json

import pytest

from armctl.config import default_config
from armctl.control.plot_log import is_cycle_log, plot_log
from armctl.control.session import session
from armctl.errors import InputError

pytest.importorskip("matplotlib")


@pytest.fixture()
def figures(monkeypatch):
    """The figures plot_log saves, kept open so the test can read what a user would see."""
    import armctl.render

    saved = []
    real = armctl.render.save_figure

    def keep(fig, out, **kwargs):
        saved.append([[t.get_text() for t in ax.get_legend().get_texts()] if ax.get_legend()
                      else [] for ax in fig.axes]
                     + [[t.get_text() for ax in fig.axes for t in ax.texts]]
                     + [[ax.get_ylabel() for ax in fig.axes]])
        real(fig, out, **kwargs)

    monkeypatch.setattr(armctl.render, "save_figure", keep)
    return saved


def _move_log(path):
    with session(default_config(), "sim", log_path=path) as ctl:
        ctl.set_tip_target(0.05, 0.15)
        for _ in range(60):
            ctl.cycle()
        ctl.log_event("note", text="halfway")
        for _ in range(20):
            ctl.cycle()
    return path


@pytest.mark.parametrize("name", ["run.jsonl", "run.csv"])
def test_a_move_log_plots_from_json_lines_and_from_csv(tmp_path, name, figures):
    log = _move_log(tmp_path / name)
    assert is_cycle_log(log)
    out = tmp_path / "run.png"
    summary = plot_log(log, out)
    assert "80 cycles" in summary and "3 events" in summary  # start, note, stop
    assert out.read_bytes()[:4] == b"\x89PNG"
    *legends, texts, labels = figures[0]
    assert "joint 1" in legends[0] and "tip position error (mm)" in legends[3]
    assert "note" in texts  # the event line is labelled
    # the controller's start record carries the limits and the margin: all of them drawn
    assert not [t for t in texts if "not in the log" in t]
    assert labels[3] == "tip error (mm)"


def test_limits_come_from_the_start_record_else_from_the_config(tmp_path, figures):
    full = _move_log(tmp_path / "run.jsonl")
    # A log without the controller's start record (an older armctl's), then one given here.
    log = tmp_path / "bare.jsonl"
    log.write_text("".join(line for line in full.read_text().splitlines(keepends=True)
                           if '"event":"start"' not in line))
    start = {"t": 0.0, "event": "start", "max_speed": [1.5] * 3, "max_accel": [8.0, 8.0, 6.0]}
    logged = tmp_path / "logged.jsonl"
    logged.write_text(json.dumps(start) + "\n" + log.read_text())
    plot_log(logged, tmp_path / "a.png", {"max_speed": 9.0, "max_accel": 9.0, "margin": 0.01})
    *legends, texts, _ = figures[0]
    assert "±max_speed 1.5 rad/s" in legends[1]  # the log's, not the config's 9
    assert "±max_accel joint 3: 6 rad/s²" in legends[2]
    assert "margin 10 mm (config)" in legends[4]
    plot_log(log, tmp_path / "b.png", {"max_speed": 1.5, "max_accel": 8.0, "margin": 0.01})
    assert "±max_speed (config) 1.5 rad/s" in figures[1][1]


def test_other_files_are_not_logs(tmp_path):
    problem = tmp_path / "p.yaml"
    problem.write_text("arm:\n  links: [0.1, 0.1]\n")
    assert not is_cycle_log(problem)
    assert not is_cycle_log(tmp_path / "missing.yaml")
    assert is_cycle_log(tmp_path / "missing.jsonl")  # by name: its faults are told as a log's
    events_only = tmp_path / "e.jsonl"
    events_only.write_text('{"t": 0.0, "event": "plan"}\n')
    with pytest.raises(InputError, match="no control cycles"):
        plot_log(events_only, tmp_path / "e.png")


def test_cycle_records_without_a_time_are_left_out_of_the_plot(tmp_path, figures):
    # a hand-edited or damaged log: a cycle with no time, one with a string for it, and an
    # event stamped `true` plot as the rest of the log (they used to raise a KeyError)
    log = _move_log(tmp_path / "run.jsonl")
    lines = log.read_text(encoding="utf-8").splitlines()
    cycles = [i for i, line in enumerate(lines) if '"cycle"' in line]
    broken = json.loads(lines[cycles[5]])
    del broken["t"]
    lines[cycles[5]] = json.dumps(broken)
    lines[cycles[6]] = json.dumps({**json.loads(lines[cycles[6]]), "t": "soon"})
    lines.append(json.dumps({"t": True, "event": "note", "text": "stamped true"}))
    log.write_text("\n".join(lines) + "\n", encoding="utf-8")
    summary = plot_log(log, tmp_path / "run.png")
    assert "78 cycles" in summary
    assert "stamped true" not in figures[0][-2]
