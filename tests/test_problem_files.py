"""Problem files and A2 scenes into Problems: the docs/reference.md format and what is rejected."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

import pytest

from armctl.errors import ConfigError, InputError
from armctl.kinematics.model import BASE
from armctl.problem import load_problems

ROOT = Path(__file__).resolve().parents[1]


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_design_example_parses_into_arm_targets_solver(tmp_path: Path) -> None:
    p = write(tmp_path, "p.yaml", """
arm:
  base: [0.0, 0.0]
  links:
    - {name: upper, length: 0.10, limits: [-2.6, 2.6]}
    - {name: fore,  length: 0.10, limits: [-2.6, 2.6]}
    - {name: hand,  length: 0.06, parent: fore, radius: 0.01}
obstacles:
  - {center: [0.12, 0.05], radius: 0.03}
start: [0.0, 0.6, 0.6]
targets:
  - {link: hand, position: [0.15, 0.10]}
  - {link: upper, position: hold}
solver: {method: sdls, damping: 0.02, tolerance: 1.0e-5, max_iterations: 50, margin: 0.02}
""")
    (prob,) = load_problems(p)
    assert prob.arm.names == ("upper", "fore", "hand")
    assert prob.arm.links[2].parent == 1 and prob.arm.links[2].radius == 0.01
    assert prob.targets[0].link == 2 and prob.targets[0].position == (0.15, 0.10)
    assert prob.targets[1].link == 0 and prob.targets[1].position is None
    assert prob.solver.method == "sdls" and prob.solver.max_iterations == 50
    assert len(prob.obstacles) == 1 and prob.name == "p"


def test_problems_list_and_json_and_shorthand_links(tmp_path: Path) -> None:
    doc = {"problems": [
        {"name": "a", "arm": {"links": [0.1, 0.1]}, "start": [0, 0.5],
         "targets": [{"position": [0.1, 0.1]}]},
        {"arm": {"links": [0.1]}, "targets": [{"link": "link1", "position": [0.1, 0.0],
                                                "orientation": 0.0}]},
    ]}
    probs = load_problems(write(tmp_path, "p.json", json.dumps(doc)))
    assert [p.name for p in probs] == ["a", "problem 2"]
    assert probs[0].targets[0].link == 1  # default: the last link
    assert probs[1].start == (0.0,) and probs[1].targets[0].orientation == 0.0


@pytest.mark.parametrize("text, fragment", [
    ("arm: {links: [0.1, .nan]}\ntargets: [{position: [0.1, 0]}]", "finite"),
    ("arm: {links: [0.1, .inf]}\ntargets: [{position: [0.1, 0]}]", "finite"),
    ("arm: {links: [0.1, 0.1]}\nstart: [0.0]\ntargets: [{position: [0.1, 0]}]", "2 angles"),
    ("arm: {links: [0.1]}\ntargets: [{position: [0.1, 0, 3]}]", "list of 2 numbers"),
    ("arm: {links: [0.1]}\ntargets: [{link: elbow, position: [0.1, 0]}]", "no link named"),
    ("arm: {links: [{name: a, length: 0.1, parent: b}, {name: b, length: 0.1}]}\n"
     "targets: [{position: [0.1, 0]}]", r"the parents form a loop \(a -> b -> a\)"),
    ("arm: {links: [{name: a, length: 0.1, parent: b}, {name: b, length: 0.1, "
     "parent: base}]}\ntargets: [{position: [0.1, 0]}]", "listed after"),
    ("arm: {links: [{name: a, length: 0.1, limits: [-1, 1]}]}\nstart: [2.0]\n"
     "targets: [{position: [0.1, 0]}]", "outside the limits"),
    ("arm: {links: [0.1]}\ntargets: [{position: [0.1, 0]}]\nsolver: {method: newton}",
     "not one of"),
    ("arm: {links: [0.1]}\ntargets: [{position: [0.1, 0]}]\nsolver: {dampin: 0.1}",
     "did you mean 'damping'"),
    ("arm: {links: [0.1]}\ntargets: [{position: [0.1, 0]}]\ngoal: 1", "unknown key 'goal'"),
    ("arm: {links: [0.1]}\ntargets: []", "non-empty list of targets"),
    ("", "empty"),
    ("arm: [unclosed", "not valid YAML"),
    ("just words", "expected a problem"),
])
def test_bad_problem_files_name_the_key_and_the_fix(tmp_path: Path, text: str,
                                                    fragment: str) -> None:
    with pytest.raises(ConfigError, match=fragment) as info:
        load_problems(write(tmp_path, "bad.yaml", text))
    assert str(info.value).startswith(str(tmp_path / "bad.yaml"))


def test_missing_file_is_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such file"):
        load_problems(tmp_path / "nope.yaml")


SCENE = {
    "joints": [
        {"id": "0", "pos_x": 400, "pos_y": 500, "locked": False},
        {"id": "1", "pos_x": 400, "pos_y": 400, "locked": False},
        {"id": "2", "pos_x": 500, "pos_y": 400, "locked": True},
        {"id": "3", "pos_x": 300, "pos_y": 400, "locked": False},
    ],
    "links": [
        {"id": "a", "first_joint_id": "1", "second_joint_id": "2"},
        {"id": "b", "first_joint_id": "0", "second_joint_id": "1"},
        {"id": "c", "first_joint_id": "1", "second_joint_id": "3"},
    ],
    "obstacles": [{"id": "o", "pos_x": 450, "pos_y": 300}],
}


def test_a2_scene_flips_y_scales_pixels_and_holds_locked_joints(tmp_path: Path) -> None:
    notes: list[str] = []
    (prob,) = load_problems(write(tmp_path, "s.json", json.dumps(SCENE)), drag="3",
                            to=(250.0, 450.0), scale=0.002, on_note=notes.append)
    arm = prob.arm
    assert arm.base == pytest.approx((0.8, -1.0))
    # links ordered parents first: b (base->1), then a and c hang off joint 1
    assert arm.links[0].parent == BASE and arm.links[1].parent == 0 and arm.links[2].parent == 0
    assert arm.lengths == pytest.approx([0.2, 0.2, 0.2])
    assert prob.start[0] == pytest.approx(math.pi / 2)  # up the screen is +y
    drag, hold = prob.targets
    assert drag.position == pytest.approx((0.5, -0.9)) and hold.position is None
    assert prob.obstacles[0].center == pytest.approx((0.9, -0.6))
    assert prob.obstacles[0].radius == pytest.approx(0.04)
    assert "y flipped" in notes[0] and "0.002" in notes[0]


@pytest.mark.parametrize("change, fragment", [
    (lambda s: s["links"].append({"id": "z", "first_joint_id": "3", "second_joint_id": "0"}),
     "without a parent"),
    (lambda s: s["links"].append({"id": "z", "first_joint_id": "0", "second_joint_id": "3"}),
     "second joint of two links"),
    (lambda s: s["links"][0].update(second_joint_id="9"), "no joint with id"),
])
def test_a2_scene_that_is_not_a_tree_is_rejected(tmp_path: Path, change: Callable[[dict], None],
                                                 fragment: str) -> None:
    scene = json.loads(json.dumps(SCENE))
    change(scene)
    with pytest.raises(ConfigError, match=fragment):
        load_problems(write(tmp_path, "s.json", json.dumps(scene)), drag="3", to=(0.0, 0.0))


@pytest.mark.parametrize("drag, fragment", [("0", "fixed base"), ("2", "locked"),
                                            ("7", "no joint")])
def test_a2_drag_must_be_a_free_joint(tmp_path: Path, drag: str, fragment: str) -> None:
    with pytest.raises(InputError, match=fragment):
        load_problems(write(tmp_path, "s.json", json.dumps(SCENE)), drag=drag, to=(0.0, 0.0))


def test_shipped_examples_load() -> None:
    shipped = sorted((ROOT / "config" / "problems").glob("*.yaml"))
    assert {"reach.yaml", "avoid_around.yaml", "avoid_impossible.yaml"} <= {p.name for p in shipped}
    for path in shipped:
        assert load_problems(path)
    assert load_problems(ROOT / "config" / "problems" / "a2-scene.json", drag="4",
                         to=(560.0, 320.0))


def test_errors_read_file_colon_key_colon_fix(tmp_path: Path) -> None:
    p = write(tmp_path, "p.yaml", "problems:\n- arm: {links: [0.1]}\n"
                                  "  targets: [{position: [0.1, 0]}]\n  solver: {method: x}\n")
    with pytest.raises(ConfigError) as info:
        load_problems(p)
    assert str(info.value).startswith(f"{p}: problems[0].solver.method: 'x' is not one of")
