"""The solve policy: deterministic answers, honest statuses, held trees, impossible targets."""

from __future__ import annotations

import ast
import functools
import itertools
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from armctl.bench import avoid, scenes
from armctl.kinematics.clearance import clearance_at, geometry
from armctl.kinematics.fk import forward
from armctl.kinematics.model import Arm
from armctl.kinematics.obstacles import Circle, HalfPlane, Segment
from armctl.kinematics.records import Problem
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.solve import solve
from armctl.kinematics.targets import Target

ROOT = Path(__file__).resolve().parents[2]
ARM = Arm.serial([0.1] * 4, [(-2.6, 2.6)] * 4, [0.004] * 4)
DESK = HalfPlane((0.0, -0.02), (0.0, 1.0))
WALL = Segment((0.24, -0.02), (0.24, 0.08), 0.005)
BEHIND_THE_WALL = Problem(ARM, (1.1, -0.2, -1.5, -0.9), (Target(3, (0.30, 0.02)),),
                          SolverSettings(margin=0.01), (DESK, WALL), "behind-the-wall")


@functools.cache
def _held_problem(index: int, cls: str = "held") -> Problem:
    sc = scenes.generate(cls, index + 1, seed=0)[index]
    return Problem(sc.arm, sc.start, sc.targets, SolverSettings(margin=scenes.MARGIN),
                   sc.obstacles, sc.name)


def _same(a, b) -> bool:
    return (a.status == b.status and np.array_equal(a.q, b.q)
            and (a.path is None) == (b.path is None)
            and (a.path is None or np.array_equal(a.path, b.path)))


def test_a_planned_answer_does_not_depend_on_the_clock(monkeypatch) -> None:
    """Every budget counts work: a clock that jumps an hour per reading changes nothing."""
    problems = [BEHIND_THE_WALL, _held_problem(1)]
    before = [solve(p, path=True) for p in problems]
    assert all(r.status == "reached" and len(r.path) != r.iterations + 1 for r in before)
    ticks = itertools.count()
    monkeypatch.setattr(time, "perf_counter", lambda: 3600.0 * next(ticks))
    after = [solve(p, path=True) for p in problems]
    assert all(_same(a, b) for a, b in zip(before, after, strict=True))
    assert not any(r.cut_short for r in after)


def test_a_planned_answer_is_the_same_under_a_competing_cpu_load() -> None:
    quiet = solve(BEHIND_THE_WALL, path=True)
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        loaded = solve(BEHIND_THE_WALL, path=True)
    finally:
        for proc in busy:
            proc.kill()
            proc.wait()
    assert _same(quiet, loaded)


@pytest.mark.slow
def test_a_cold_jit_cache_gives_the_warm_answer(tmp_path: Path) -> None:
    """A fresh process with an empty numba cache compiles everything first: same answer."""
    import json

    file = ROOT / "config" / "problems" / "avoid_around.yaml"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    out = subprocess.run([sys.executable, "-m", "armctl.cli", "solve", str(file), "--json",
                          "--path"], env=env, capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    from armctl.problem import load_problems

    for line, problem in zip(out.stdout.splitlines(), load_problems(file), strict=True):
        cold, warm = json.loads(line), solve(problem, path=True)
        assert cold["status"] == warm.status == "reached"
        assert cold["q"] == [float(v) for v in warm.q]
        assert cold["path"] == [[float(v) for v in w] for w in warm.path]


def test_a_wall_clock_cap_is_the_callers_and_a_result_it_cut_says_so() -> None:
    capped = solve(BEHIND_THE_WALL, path=True, time_limit=0.0)
    assert capped.cut_short and capped.status == "blocked"
    full = solve(BEHIND_THE_WALL, path=True)
    assert not full.cut_short and full.status == "reached"


def test_a_wall_clock_cap_does_not_count_time_spent_compiling_kernels() -> None:
    """A cold JIT cache compiles inside the first plan: that one-off must not spend the
    caller's cap (the first `armctl move` on a fresh machine was 'cut short after 2 s')."""
    import time

    from numba.core import event

    from armctl.kinematics.jit import search_clock

    before = search_clock()
    with event.trigger_event("numba:compile", data={"dispatcher": None}):
        with event.trigger_event("numba:compile", data={"dispatcher": None}):  # a callee
            time.sleep(0.3)
    assert search_clock() - before < 0.15


def test_plan_time_in_a_problem_file_is_one_line_naming_its_replacement(tmp_path, capsys):
    from armctl.cli import main

    p = tmp_path / "old.yaml"
    p.write_text("arm: {links: [0.1, 0.1]}\ntargets: [{position: [0.1, 0.1]}]\n"
                 "solver: {plan_time: 1.0}\n")
    assert main(["solve", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "solver.plan_time" in err and "plan_nodes" in err


@pytest.mark.parametrize("obstacle, words", [
    (Circle((0.0, 0.0), 0.05), "covers the arm's base"),
    (Circle((0.15, 0.0), 0.02), "overlaps the arm by"),
])
def test_a_start_that_overlaps_an_obstacle_is_infeasible_and_names_it(obstacle, words) -> None:
    far = Circle((-0.3, -0.3), 0.01)
    p = Problem(ARM, (0.0, 0.0, 0.0, 0.0), (Target(3, (0.1, 0.25)),),
                SolverSettings(margin=0.01), (far, obstacle))
    r = solve(p, path=True)
    assert r.status == "infeasible" and r.min_clearance < 0
    assert np.array_equal(r.q, np.zeros(4)) and len(r.path) == 1  # nothing moved
    assert r.detail.startswith("obstacle 2 (circle at") and words in r.detail


def test_the_cli_prints_why_a_start_is_infeasible_and_exits_1(tmp_path, capsys) -> None:
    from armctl.cli import main

    p = tmp_path / "over.yaml"
    p.write_text("name: over-the-base\narm: {links: [0.1, 0.1]}\n"
                 "obstacles: [{center: [0.0, 0.0], radius: 0.05}]\n"
                 "targets: [{position: [0.1, 0.1]}]\n")
    assert main(["solve", str(p)]) == 1
    out = capsys.readouterr().out
    assert "infeasible" in out
    assert "over-the-base: infeasible: obstacle 1 (circle at (0, 0) m, radius 0.05 m) covers " \
           "the arm's base" in out


def test_a_start_inside_the_margin_only_gains_clearance_until_it_is_out() -> None:
    arm = Arm.serial([0.1] * 4, [(-2.6, 2.6)] * 4, [0.004] * 4)
    start = np.array([0.0, 0.0, 0.0, 0.0])
    cup = Circle((0.2, -0.04), 0.03)  # 6 mm from the link: inside the 10 mm margin
    geo = geometry(arm, (cup,))
    c0 = clearance_at(geo, start)
    assert 0 < c0 < 0.01
    r = solve(Problem(arm, tuple(start), (Target(3, (0.0, 0.3)),), SolverSettings(margin=0.01),
                      (cup,)), path=True)
    assert r.status == "reached"
    seen = c0
    for a, b in zip(r.path[:-1], r.path[1:], strict=True):
        for s in np.linspace(0.0, 1.0, 11):
            c = clearance_at(geo, a + s * (b - a))
            if seen >= 0.01:
                break
            assert c >= seen - 2e-4  # never loses more than the edge resolution
            seen = max(seen, c)


def test_orientation_error_is_its_own_field_with_its_own_tolerance() -> None:
    arm = Arm.serial([0.1, 0.1, 0.06], [(-2.6, 2.6)] * 3)
    target = (Target(2, (0.12, 0.10), math.radians(30)),)
    r = solve(Problem(arm, (0.0, 0.6, 0.6), target))
    assert r.status == "reached"
    assert r.error <= 1e-4 and r.orientation_error is not None
    assert r.orientation_error <= SolverSettings().orientation_tolerance
    pose = forward(arm, r.q)
    assert r.error == pytest.approx(float(np.linalg.norm(pose.tips[2] - (0.12, 0.10))), abs=1e-12)
    # a pose that is within 1 mm but 0.1 rad off is not reached, and says which is short
    loose = SolverSettings(tolerance=1e-3, orientation_tolerance=0.2, max_iterations=3)
    r = solve(Problem(arm, (0.0, 0.6, 0.6), target, loose))
    assert (r.status == "reached") == (r.error <= 1e-3 and r.orientation_error <= 0.2)
    assert solve(Problem(arm, (0.0, 0.6, 0.6), (Target(2, (0.12, 0.10)),))) \
        .orientation_error is None


@pytest.mark.parametrize("cls, index", [("tree", 39), ("held", 1),
                                        pytest.param("held", 14, marks=pytest.mark.slow)])
# the local solve stalls on all three; making 15 held scenes takes a few seconds
def test_a_held_tree_among_circles_is_planned_keeping_the_hold_between_waypoints(cls, index):
    """The planner searches the poses that keep the locked tip home, so it stays put along the
    whole planned path, between its waypoints too (checked at 40 points of every segment)."""
    p = _held_problem(index, cls)
    r = solve(p, path=True)
    assert r.status == "reached" and r.error <= 1e-3 and len(r.path) != r.iterations + 1
    held = p.targets[1].link
    home = forward(p.arm, np.asarray(p.start)).tips[held]
    drift = max(float(np.linalg.norm(forward(p.arm, a + s * (b - a)).tips[held] - home))
                for a, b in zip(r.path[:-1], r.path[1:], strict=True)
                for s in np.linspace(0, 1, 41))
    assert drift <= 1e-3
    assert r.min_clearance >= p.solver.margin - 2e-4


def test_an_impossible_target_ends_at_the_best_pose_an_independent_search_finds() -> None:
    """impossible-015: the local solve rests 222 mm short against a circle; a 110 mm pose is
    reachable and the solver must find it."""
    sc = scenes.generate("impossible", 16, seed=0)[15]
    row = avoid.run_scene(sc, "constraint")
    assert row["status"] == "unreachable" and not row["collided"]
    assert row["error"] <= row["best_error"] + 5e-3 and row["best_error"] < 0.115


def test_a_target_inside_a_circle_is_blocked_even_when_the_start_is_curled_up() -> None:
    """impossible-018 (seed 2): the plain solve from this start rests against its limits; the
    target is within reach, so it is the circle, not the arm, that stops it."""
    sc = scenes.generate("impossible", 19, seed=2)[18]
    r = solve(Problem(sc.arm, sc.start, sc.targets, SolverSettings(margin=scenes.MARGIN),
                      sc.obstacles))
    assert r.status == "blocked" and r.min_clearance >= scenes.MARGIN - 2e-4


LAYERS = ["records", "free", "avoidance", "planning", "solve"]


def _imports(path: Path) -> list[tuple[str, bool]]:
    """(module, at top level) for every armctl.kinematics import in a file."""
    tree = ast.parse(path.read_text())
    top = {id(node) for node in tree.body}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and \
                node.module.startswith("armctl.kinematics"):
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            out += [(n, id(node) in top) for n in names]
    return out


def test_kinematics_imports_run_one_way_model_ik_avoidance_planning_solve() -> None:
    pkg = ROOT / "armctl" / "kinematics"
    files = {"free": pkg / "free.py", "avoidance": pkg / "avoidance" / "__init__.py",
             "planning": pkg / "planning.py", "records": pkg / "records.py"}
    for layer, file in files.items():
        above = LAYERS[LAYERS.index(layer) + 1:]
        for module, _ in _imports(file):
            assert not any(module == f"armctl.kinematics.{a}" for a in above), (file, module)
    # the one function-level import is the compiled kernel's (numba loads slowly), no cycle
    kernel = {"armctl.kinematics.ik", "armctl.kinematics.ik.kernel"}
    for file in (*files.values(), pkg / "solve.py"):
        lazy = {m for m, top in _imports(file) if not top}
        assert lazy <= kernel, (file, lazy)


def test_the_engine_imports_nothing_above_it() -> None:
    """model, numeric, fk, ik/ and clearance are the engine: they never import the policy
    layers (free solve, batch, avoidance, planning, solve), even inside a function."""
    pkg = ROOT / "armctl" / "kinematics"
    engine = [*sorted((pkg / "ik").glob("*.py")),
              *(pkg / f"{m}.py" for m in ("model", "numeric", "fk", "jacobian", "clearance",
                                          "targets", "obstacles", "settings"))]
    above = ("free", "batch", "avoidance", "planning", "solve", "records")
    for file in engine:
        for module, _ in _imports(file):
            assert not any(module == f"armctl.kinematics.{a}" or
                           module.startswith(f"armctl.kinematics.{a}.") for a in above), \
                (file.name, module)
