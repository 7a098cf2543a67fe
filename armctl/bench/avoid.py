"""`armctl bench avoid`: obstacle avoidance quality and cost on seeded scenes (issue 3 goals).

For each avoidance mode and scene class (`armctl.bench.scenes`) it reports the reach rate (tip
within 1 mm, status reached, no collision), the collision rate (any link capsule penetrating any
obstacle anywhere on the returned path, checked by the conservative edge walk at 0.2 mm), the
median minimum clearance, the median time per iteration and per solve. Impossible scenes also
report whether the status is right (blocked inside a circle, unreachable beyond reach), whether
the final error is within 5 mm of the best collision-free pose that an independent global search
finds (`independent_best`: uniform samples, pattern-search refinement under the clearance
constraint) and the arm can get to from its start (a planned collision-free path), and whether
the arm is at rest; tree and held scenes the largest drift of the locked tip along the path
(checked at 20 points of every straight segment, as the robot would follow it). Moving scenes
are drags: the target moves over 100 frames of 10 ms while the circles move toward the arm.
The held-out classes (`armctl.bench.heldout`: ``heldout-tree``, ``heldout-impossible``) are
generated and scored apart from all of this, from issue 8's words, at margin 2 mm; by default
they run in the `constraint` mode only (the issue's goals are for it).
Finally a micro-benchmark times one `constraint` iteration (8 links, 4 circles) in isolation.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from collections.abc import Sequence

import numpy as np

from armctl.bench import heldout
from armctl.bench import scenes as scene_gen
from armctl.errors import InputError
from armctl.kinematics.avoidance import filter_for, make_step_filter
from armctl.kinematics.clearance import clearance_at, geometry, moved_all, path_clearance
from armctl.kinematics.fk import forward
from armctl.kinematics.ik.loop import ik_step
from armctl.kinematics.obstacles import Obstacle
from armctl.kinematics.planning import Budget, Space, drag, rrt_connect
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.solve import Problem, solve
from armctl.kinematics.targets import Target, resolve_holds

MODES: tuple[str, ...] = ("constraint", "nullspace", "none")
DEFAULT_COUNTS = {"open": 60, "squeeze": 60, "trap": 80, "impossible": 40, "tree": 40,
                  "held": 30, "moving": 30, "heldout-tree": 30, "heldout-impossible": 30}
CLASSES = (*scene_gen.CLASSES, *heldout.CLASSES)
REACH_TOL = 1e-3
INDEPENDENT_SAMPLES = 3000  # uniform samples of the independent nearest-pose search
INDEPENDENT_STARTS = 12  # of which the nearest feasible are refined by pattern search
CONNECT_NODES = 20000  # RRT-Connect budget to certify that a better pose is reachable


def settings_for(mode: str) -> SolverSettings:
    return SolverSettings(avoidance=mode, margin=scene_gen.MARGIN)


def _obstacle_clearance(scene: scene_gen.Scene, path: np.ndarray,
                        obstacles: tuple[Obstacle, ...] | None = None) -> float:
    geo = geometry(scene.arm, scene.obstacles if obstacles is None else obstacles, False)
    return path_clearance(geo, path)


def _drift(scene: scene_gen.Scene, path: np.ndarray) -> float:
    """The largest distance of any locked tip from where it started, over the path (checked at
    every waypoint and at 20 points along each straight segment)."""
    holds = [t.link for t in scene.targets if t.position is None]
    if not holds:
        return 0.0
    q0 = np.asarray(scene.start)
    home = forward(scene.arm, q0).tips[holds]
    worst = 0.0
    for a, b in zip(path[:-1], path[1:], strict=True):
        for s in np.linspace(0.0, 1.0, 21):
            tips = forward(scene.arm, a + s * (b - a)).tips[holds]
            worst = max(worst, float(np.max(np.linalg.norm(tips - home, axis=1))))
    return worst


def independent_best(scene: scene_gen.Scene, margin: float, seed: int,
                     samples: int = INDEPENDENT_SAMPLES,
                     starts: int = INDEPENDENT_STARTS) -> list[tuple[float, np.ndarray]]:
    """The best collision-free poses for the scene's target found by a global search written
    apart from the solver's (it shares only FK and the clearance function): uniform samples
    over the joint limits, the `starts` nearest feasible ones refined by a derivative-free
    pattern search (the joint axes and random directions, steps halved from 0.2 rad to 1e-4 rad)
    that accepts only moves keeping every clearance >= margin. (error, q), nearest first."""
    arm = scene.arm
    geo = geometry(arm, scene.obstacles)
    rng = np.random.default_rng([seed, 477])
    link = scene.targets[0].link
    goal = np.asarray(scene.targets[0].position)

    def err(q: np.ndarray) -> float:
        return float(np.linalg.norm(forward(arm, q).tips[link] - goal))

    qs = rng.uniform(arm.lower, arm.upper, (samples, arm.n))
    feasible = [(err(q), q) for q in qs if clearance_at(geo, q) >= margin]
    feasible.sort(key=lambda item: item[0])
    out = []
    for e, q in feasible[:starts]:
        step = 0.2
        while step > 1e-4:
            dirs = np.vstack([np.eye(arm.n), rng.normal(size=(2 * arm.n, arm.n))])
            dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
            moved = False
            for d in np.vstack([dirs, -dirs]):
                trial = np.clip(q + step * d, arm.lower, arm.upper)
                te = err(trial)
                if te < e - 1e-9 and clearance_at(geo, trial) >= margin:
                    q, e, moved = trial, te, True
            if not moved:
                step /= 2
        out.append((e, q))
    out.sort(key=lambda item: item[0])
    return out


def _best_free_error(scene: scene_gen.Scene, settings: SolverSettings, seed: int,
                     floor: float) -> float:
    """The least target error of a collision-free pose the arm can get to, by the independent
    search: its poses better than the solver's answer (`floor`) by more than 5 mm are checked,
    nearest first, for a collision-free path from the start (RRT-Connect, 20,000 nodes); a pose
    in another connected part of the free space (a circle the arm cannot swing past) does not
    count."""
    geo = geometry(scene.arm, scene.obstacles)
    start = np.asarray(scene.start)
    space = Space(geo, settings.margin, start)
    rng = np.random.default_rng(seed)
    for e, q in independent_best(scene, settings.margin, seed):
        if e >= floor - 5e-3:
            break
        if rrt_connect(space, start, [q], rng, Budget(CONNECT_NODES)) is not None:
            return e
    return floor


def _at_rest(scene: scene_gen.Scene, q: np.ndarray, settings: SolverSettings) -> bool:
    """50 more control cycles (`ik_step` with the filter) move the tip by less than 1 mm."""
    targets = resolve_holds(scene.arm, np.asarray(scene.start), scene.targets)
    filt = make_step_filter(scene.arm, scene.obstacles, settings)
    q0 = q
    for _ in range(50):
        q = ik_step(scene.arm, q, targets, settings, step_filter=filt)
    moved = forward(scene.arm, q).tips[-1] - forward(scene.arm, q0).tips[-1]
    return bool(np.linalg.norm(moved) < 1e-3)


def run_scene(scene: scene_gen.Scene | heldout.Scene, mode: str) -> dict:
    if isinstance(scene, heldout.Scene):
        return heldout.score(scene, mode)
    settings = settings_for(mode)
    if scene.cls == "moving":
        return _run_drag(scene, settings)
    problem = Problem(scene.arm, scene.start, scene.targets, settings, scene.obstacles,
                      scene.name)
    result = solve(problem, path=True)
    path = result.path if result.path is not None else np.array([result.q])
    clear = _obstacle_clearance(scene, path)
    row = {
        "name": scene.name,
        "status": result.status,
        "error": float(result.error),
        "collided": bool(clear < 0.0),
        "min_clearance": float(clear),
        "reported_clearance": result.min_clearance,
        "iterations": int(result.iterations),
        "time_ms": float(result.time_ms),
        "planned": len(path) != result.iterations + 1,  # a planned path is not the iterates
    }
    row["reached"] = (result.status == "reached" and result.error <= REACH_TOL
                      and not row["collided"])
    if scene.cls in ("tree", "held"):
        row["drift"] = _drift(scene, path)
    if scene.cls == "impossible":
        target = scene.targets[0].position
        assert target is not None
        outside = math.hypot(*target) > scene.arm.reach
        row["expected"] = "unreachable" if outside else "blocked"
        row["status_ok"] = result.status == row["expected"]
        best = _best_free_error(scene, settings_for("constraint"), 7, result.error)
        row["best_error"] = best
        row["error_ok"] = bool(result.error <= best + 5e-3)
        row["at_rest"] = _at_rest(scene, result.q, settings_for("constraint"))
    return row


def _run_drag(scene: scene_gen.Scene, settings: SolverSettings) -> dict:
    arm = scene.arm
    q0 = np.asarray(scene.start)
    tip0 = forward(arm, q0).tips[-1]
    goal = np.asarray(scene.targets[0].position)
    frames = [(Target(arm.n - 1, tuple(float(v) for v in tip0 + (goal - tip0) * min(1.0, f / 60))),)
              for f in range(1, scene_gen.FRAMES + 1)]

    def make(geo, s):
        return filter_for(geo, s)

    t0 = time.perf_counter()
    run = drag(arm, q0, frames, scene.obstacles, settings, scene_gen.FRAME_DT, make)
    ms = (time.perf_counter() - t0) * 1e3
    # obstacle-only clearance of every frame's motion against the circles at that frame's end
    worst = math.inf
    for f in range(len(frames)):
        obs = moved_all(scene.obstacles, (f + 1) * scene_gen.FRAME_DT)
        worst = min(worst, _obstacle_clearance(scene, run.q[f:f + 2], obs))
        obs_now = moved_all(scene.obstacles, f * scene_gen.FRAME_DT)
        worst = min(worst, _obstacle_clearance(scene, run.q[f:f + 1], obs_now))
    err = float(run.error[-1])
    return {"name": scene.name, "status": "reached" if err <= REACH_TOL else "blocked",
            "error": err, "collided": bool(worst < 0.0), "min_clearance": float(worst),
            "reported_clearance": float(np.min(run.clearance)),
            "iterations": len(frames) * 5, "time_ms": ms, "planned": False,
            "reached": bool(err <= REACH_TOL and worst >= 0.0)}


def summarise(rows: Sequence[dict]) -> dict:
    n = len(rows)
    out = {
        "scenes": n,
        "reach": sum(r["reached"] for r in rows) / n,
        "collide": sum(r["collided"] for r in rows) / n,
        "median_min_clearance_mm": 1e3 * statistics.median(r["min_clearance"] for r in rows),
        "median_solve_ms": statistics.median(r["time_ms"] for r in rows),
        "median_iteration_us": 1e3 * statistics.median(
            r["time_ms"] / max(1, r["iterations"]) for r in rows),
    }
    planned = [r["time_ms"] for r in rows if r["planned"] and r["status"] == "reached"]
    if planned:
        out["planned"] = len(planned)
        out["median_planned_solve_ms"] = statistics.median(planned)
    if rows and "drift" in rows[0]:
        out["max_drift_mm"] = 1e3 * max(r["drift"] for r in rows)
        out["drift_ok"] = sum(r["drift"] <= 1e-3 for r in rows) / n
    if rows and "margin_kept" in rows[0]:  # held-out rows: sampled densely along the path
        out["margin_kept"] = sum(r["margin_kept"] for r in rows) / n
    if rows and "status_ok" in rows[0]:
        out["status_ok"] = sum(r["status_ok"] for r in rows) / n
        out["error_within_5mm_of_best"] = sum(r["error_ok"] for r in rows) / n
        out["at_rest"] = sum(r["at_rest"] for r in rows) / n
    return out


def iteration_micro(seed: int = 0, scenes: int = 20, steps: int = 50) -> dict:
    """The cost of one `constraint` iteration for 8 links and 4 circles, on squeeze scenes:
    the compiled loop `solve` uses (median over scenes of its time per iteration), and the
    controller's path (`ik_step` with the filter: the reference numpy loop plus the filter;
    median over single steps, and the filter alone)."""
    from armctl.kinematics.avoidance.fast import constrained_iterate

    rng = np.random.default_rng(seed)
    per_iteration, total, filt_only = [], [], []
    made = 0
    while made < scenes:
        sc = scene_gen.make_squeeze(rng, 8, 4)
        if sc is None:
            continue
        made += 1
        arm, start, targets, obs = sc
        settings = settings_for("constraint")
        geo = geometry(arm, obs)
        constrained_iterate(geo, np.asarray(start), targets, settings)  # warm the kernels
        t0 = time.perf_counter()
        run = constrained_iterate(geo, np.asarray(start), targets, settings)
        per_iteration.append((time.perf_counter() - t0) / max(1, run.iterations))
        filt = make_step_filter(arm, obs, settings)
        assert filt is not None
        timed = _Timed(filt)
        q = np.asarray(start)
        for _ in range(steps):
            t0 = time.perf_counter()
            q = ik_step(arm, q, targets, settings, step_filter=timed)
            total.append(time.perf_counter() - t0)
            filt_only.append(timed.last)
    return {"links": 8, "circles": 4,
            "median_iteration_us": 1e6 * statistics.median(per_iteration),
            "median_ik_step_us": 1e6 * statistics.median(total),
            "median_filter_us": 1e6 * statistics.median(filt_only)}


class _Timed:
    def __init__(self, inner):
        self.inner, self.last = inner, 0.0

    def __call__(self, ctx):
        t0 = time.perf_counter()
        out = self.inner(ctx)
        self.last = time.perf_counter() - t0
        return out


def run(counts: dict[str, int], modes: Sequence[str], seed: int,
        heldout_modes: Sequence[str] = ("constraint",)) -> dict:
    """Every class of `counts` in every mode of `modes`; the held-out classes only in
    `heldout_modes`."""
    report: dict = {"seed": seed, "modes": {}}
    generated = {cls: (heldout.generate if cls in heldout.CLASSES else scene_gen.generate)(
        cls, c, seed) for cls, c in counts.items() if c > 0}
    for mode in modes:
        report["modes"][mode] = {}
        for cls, group in generated.items():
            if cls in heldout.CLASSES and mode not in heldout_modes:
                continue
            rows = [run_scene(sc, mode) for sc in group]
            report["modes"][mode][cls] = summarise(rows)
    report["constraint_iteration"] = iteration_micro(seed)
    return report


def _print(report: dict) -> None:
    print(f"armctl bench avoid (seed {report['seed']}): reach = tip within 1 mm and no collision")
    head = f"{'mode':<11}{'class':<19}{'n':>4}{'reach':>8}{'collide':>9}{'clear mm':>10}" \
           f"{'it µs':>8}{'solve ms':>10}  other"
    print(head)
    for mode, classes in report["modes"].items():
        for cls, s in classes.items():
            other = []
            if "median_planned_solve_ms" in s:
                other.append(f"planned {s['planned']}: median "
                             f"{s['median_planned_solve_ms']:.1f} ms")
            if "max_drift_mm" in s:
                other.append(f"locked tip drift max {s['max_drift_mm']:.3f} mm")
            if "margin_kept" in s:
                other.append(f"margin kept {s['margin_kept']:.0%}")
            if "status_ok" in s:
                other.append(f"status ok {s['status_ok']:.0%}, within 5 mm of best "
                             f"{s['error_within_5mm_of_best']:.0%}, at rest {s['at_rest']:.0%}")
            print(f"{mode:<11}{cls:<19}{s['scenes']:>4}{s['reach']:>8.1%}{s['collide']:>9.1%}"
                  f"{s['median_min_clearance_mm']:>10.2f}{s['median_iteration_us']:>8.0f}"
                  f"{s['median_solve_ms']:>10.1f}  {'; '.join(other)}")
    it = report["constraint_iteration"]
    print(f"constraint iteration, {it['links']} links and {it['circles']} circles: median "
          f"{it['median_iteration_us']:.0f} µs (compiled loop of solve); ik_step + filter "
          f"{it['median_ik_step_us']:.0f} µs, the filter alone {it['median_filter_us']:.0f} µs")


def handler(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.scale) and args.scale > 0):
        raise InputError(f"--scale must be a finite number > 0, got {args.scale}")
    counts = dict(DEFAULT_COUNTS)
    if args.classes:
        counts = {c: counts[c] for c in args.classes}
    if args.scale != 1.0:
        counts = {c: max(1, round(v * args.scale)) for c, v in counts.items()}
    modes = args.modes or MODES
    # held-out classes named on the command line run in every mode asked for
    report = run(counts, modes, args.seed, modes if args.classes else ("constraint",))
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        _print(report)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("avoid", help="obstacle avoidance: reach, collisions, clearance, cost")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--seed", type=int, default=0, help="scene generator seed (default 0)")
    p.add_argument("--scale", type=float, default=1.0,
                   help="multiply every class's scene count (default 1: 400 scenes)")
    p.add_argument("--classes", nargs="+", choices=CLASSES, help="only these classes")
    p.add_argument("--modes", nargs="+", choices=MODES, help="only these avoidance modes")
    p.set_defaults(func=handler)

