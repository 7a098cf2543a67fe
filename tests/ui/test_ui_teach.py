"""The A2 mode's scene: locks hold, obstacles keep their margin, files round-trip."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from armctl.config import default_config
from armctl.errors import ConfigError
from armctl.kinematics.fk import forward
from armctl.problem import load_problems
from armctl.ui.teach import TeachScene, dump, load_scene


def _scene() -> TeachScene:
    c = default_config()
    return TeachScene(c.arm, c.home(), c.obstacles, c.control.solver_settings())


def test_a_locked_joint_holds_while_the_tip_is_dragged_step_by_step() -> None:
    s = _scene()
    s.running = False
    s.toggle_lock(1)
    elbow = forward(s.arm, s.q).tips[1].copy()
    s.set_drag(2, 0.02, 0.19)
    for k in range(1, 41):
        s.step(1)
        assert s.iterations == k or s.status != "iterating"
        assert np.linalg.norm(forward(s.arm, s.q).tips[1] - elbow) < 1e-4
        if s.status != "iterating":
            break
    assert s.iterations > 3


@pytest.mark.parametrize("method", ["transpose", "pinv", "dls", "sdls"])
def test_an_added_obstacle_keeps_its_margin_on_every_iteration(method: str) -> None:
    s = _scene()
    s.set_settings(method=method, avoidance="constraint", damping=0.03)
    s.add_circle(-0.02, 0.175, 0.02)  # on the way from the home tip (0.063, 0.174)
    s.set_drag(2, -0.10, 0.16)
    start = forward(s.arm, s.q).tips[-1].copy()
    for _ in range(200):
        s.step(1)
        assert s.clearance() >= s.settings.margin - 1e-6
        if s.status != "iterating":
            break
    assert np.linalg.norm(forward(s.arm, s.q).tips[-1] - start) > 0.01


def test_obstacles_are_moved_resized_and_deleted() -> None:
    s = _scene()
    n = len(s.obstacles)
    i = s.add_circle(0.1, 0.1, 0.02)
    s.move_obstacle(i, 0.12, 0.08, 0.03)
    assert s.obstacles[i].center == (0.12, 0.08) and s.obstacles[i].radius == 0.03
    s.delete_obstacle(i)
    assert len(s.obstacles) == n


def test_an_a2_save_loads_back_and_armctl_solve_reads_it(tmp_path: Path) -> None:
    s = _scene()
    s.toggle_lock(0)
    text = dump(s.to_a2(), "a2")
    back = load_scene(text, "scene.json")
    np.testing.assert_allclose(back.arm.lengths, s.arm.lengths, atol=1e-6)
    np.testing.assert_allclose(forward(back.arm, back.q).tips, forward(s.arm, s.q).tips,
                               atol=1e-6)
    assert sorted(back.locks) == [0]
    np.testing.assert_allclose([ob.center for ob in back.obstacles],
                               [ob.center for ob in s.obstacles], atol=1e-6)
    path = tmp_path / "scene.json"
    path.write_text(text)
    data = json.loads(text)
    joint = data["joints"][-1]
    (p,) = load_problems(path, drag=joint["id"], to=(joint["pos_x"] - 5, joint["pos_y"]))
    assert p.arm.n == s.arm.n and any(t.held for t in p.targets)


def test_a_problem_save_loads_back_with_its_drag_locks_and_settings(tmp_path: Path) -> None:
    s = _scene()
    s.set_settings(method="sdls", avoidance="nullspace", damping=0.02, margin=0.015)
    s.toggle_lock(1)
    s.set_drag(2, 0.05, 0.2)
    text = dump(s.to_problem(), "problem")
    path = tmp_path / "scene.yaml"
    path.write_text(text)
    (p,) = load_problems(path)  # what `armctl solve scene.yaml` reads
    assert p.solver.method == "sdls" and p.solver.avoidance == "nullspace"
    assert p.solver.margin == 0.015 and p.obstacles == s.obstacles
    np.testing.assert_allclose(p.start, s.q)
    back = load_scene(text, "scene.yaml")
    assert back.drag is not None and back.drag.link == 2 and back.drag.position == (0.05, 0.2)
    assert sorted(back.locks) == [1]


def test_a_bad_file_says_which_key() -> None:
    with pytest.raises(ConfigError, match="arm.links"):
        load_scene("arm: {links: [0.1, -1]}\n", "bad.yaml")
