"""`armctl render` and the obstacle fields of `armctl solve --json`."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from armctl.cli import main
from armctl.errors import InputError

CONFIG = Path(__file__).resolve().parents[2] / "config" / "problems"

PROBLEM = """
arm:
  links:
    - {name: l1, length: 0.10, limits: [-2.6, 2.6], radius: 0.004}
    - {name: l2, length: 0.10, limits: [-2.6, 2.6], radius: 0.004}
    - {name: l3, length: 0.10, limits: [-2.6, 2.6], radius: 0.004}
    - {name: l4, length: 0.10, limits: [-2.6, 2.6], radius: 0.004}
obstacles:
  - {center: [0.20, 0.20], radius: 0.04}
start: [0.0, 0.3, 0.3, 0.3]
targets:
  - {position: [0.0, 0.30]}
solver: {margin: 0.01}
"""


def test_render_writes_a_png_of_the_solved_scene(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    problem = tmp_path / "squeeze.yaml"
    problem.write_text(PROBLEM)
    out = tmp_path / "scene.png"
    assert main(["render", str(problem), "--out", str(out), "--path"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "reached" in capsys.readouterr().out


def test_render_without_matplotlib_says_what_to_install(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    from armctl.render import require_matplotlib

    with pytest.raises(InputError, match=r"armctl\[plot\]"):
        require_matplotlib()
    problem = tmp_path / "p.yaml"
    problem.write_text(PROBLEM)
    assert main(["render", str(problem), "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "armctl[plot]" in err and "Traceback" not in err


def test_solve_json_reports_min_clearance_over_the_whole_planned_path(tmp_path, capsys):
    problem = tmp_path / "squeeze.yaml"
    problem.write_text(PROBLEM)
    assert main(["solve", str(problem), "--json", "--path"]) == 0
    row = json.loads(capsys.readouterr().out.splitlines()[0])
    assert row["status"] == "reached"
    assert row["min_clearance"] >= 0.01 - 2e-4
    assert row["path"][0] == pytest.approx([0.0, 0.3, 0.3, 0.3])


def test_the_shipped_obstacle_examples_solve(capsys):
    assert main(["solve", str(CONFIG / "avoid_around.yaml"), "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["status"] for r in rows] == ["reached"] * 3
    assert all(r["min_clearance"] >= 0.01 - 2e-4 for r in rows)
    assert main(["solve", str(CONFIG / "avoid_impossible.yaml"), "--json"]) == 1
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["status"] for r in rows] == ["blocked", "unreachable"]


@pytest.fixture()
def drawn(monkeypatch):
    """What each saved figure shows: per visible panel its title, legend texts and view."""
    pytest.importorskip("matplotlib")
    import armctl.render

    saved = []
    real = armctl.render.save_figure

    def keep(fig, out, **kwargs):
        saved.append([{"title": ax.get_title(),
                       "legend": [t.get_text() for t in ax.get_legend().get_texts()]
                       if ax.get_legend() else [],
                       "view": (*ax.get_xlim(), *ax.get_ylim())}
                      for ax in fig.axes if ax.get_visible()])
        real(fig, out, **kwargs)

    monkeypatch.setattr(armctl.render, "save_figure", keep)
    return saved


def test_problem_pictures_explain_themselves(tmp_path, capsys, drawn):
    out = tmp_path / "reach.png"
    assert main(["render", str(CONFIG / "reach.yaml"), "--out", str(out)]) == 0
    panels = {p["title"].split("\n")[0]: p for p in drawn[0]}
    reach, far, hold = panels["reach-hand"], panels["out-of-reach"], panels["hold-elbow"]
    assert reach["title"].startswith("reach-hand\nreached, error")
    assert "clearance" not in reach["title"]  # no obstacles: no "clearance -"
    assert "target, reached" in reach["legend"] and "result" in reach["legend"]
    assert "target, not reached" in far["legend"] and "target, reached" not in far["legend"]
    assert "held tip" in hold["legend"]


def test_a_moving_obstacle_and_its_arrow_stay_in_frame(tmp_path, capsys, drawn):
    from armctl.problem import load_problems

    (problem,) = load_problems(CONFIG / "avoid_moving.yaml")
    assert main(["render", str(CONFIG / "avoid_moving.yaml"), "--out",
                 str(tmp_path / "m.png"), "--path"]) == 0
    (panel,) = drawn[0]
    x0, x1, y0, y1 = panel["view"]
    for ob in problem.obstacles:
        cx, cy = ob.center
        for x, y in ((cx - ob.radius, cy - ob.radius), (cx + ob.radius, cy + ob.radius),
                     (cx + ob.velocity[0], cy + ob.velocity[1])):
            assert x0 <= x <= x1 and y0 <= y <= y1, (ob, panel["view"])
    assert "obstacle velocity (1 s)" in panel["legend"] and "tip path" in panel["legend"]
    assert "clearance" in panel["title"] and "margin 10 mm" in panel["legend"]


def test_demo_picture_marks_an_unreached_waypoint(tmp_path, drawn):
    import numpy as np

    from armctl.config import default_config
    from armctl.control.demo import save_picture, tour

    config = default_config()
    points = tour(config.arm, config.obstacles, config.control.margin)
    q = np.asarray(config.home(), dtype=float)
    reached = [i != 4 for i in range(len(points))]
    assert save_picture(config.arm, config.obstacles, q, points, [np.zeros(3), q],
                        str(tmp_path / "d.png"), config.control.margin, reached=reached) is None
    assert save_picture(config.arm, config.obstacles, q, points, [np.zeros(3), q],
                        str(tmp_path / "e.png"), config.control.margin,
                        reached=[True] * len(points)) is None
    missed, all_reached = drawn[0][0]["legend"], drawn[1][0]["legend"]
    assert "waypoint NOT reached" in missed and "waypoints reached, in order" in missed
    assert "waypoint NOT reached" not in all_reached
