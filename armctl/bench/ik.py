"""`armctl bench ik`: IK success and speed per method on serial arms of 3, 6 and 12 links.

Seeded random targets: reachable ones are tips of random poses inside the limits; unreachable
ones lie 5–100 % beyond the stretched arm, where the true distance left is |target| − reach.
Single solves go through the public API (`armctl.solve(problem)`), timed per call; the batch
mode times `armctl.solve_batch` over many targets for one arm.

Peers, in the same run: roboticstoolbox's `ik_LM` (Levenberg–Marquardt in C++) on the same
planar chains and targets when `roboticstoolbox-python` is installed (it is not a dependency);
a plain numpy batch DLS (every row one iteration per vectorised step) against `solve_batch`;
and one iteration of the control loop's constrained step (8 links, 4 circles), the step filter
that runs the DAQP damper QP when a damper binds.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from functools import partial
from typing import Any

import numpy as np

from armctl.kinematics.batch import solve_batch
from armctl.kinematics.fk import forward
from armctl.kinematics.model import Arm
from armctl.kinematics.settings import METHODS, SolverSettings
from armctl.kinematics.solve import Problem, solve
from armctl.kinematics.targets import Target

LINK_COUNTS = (3, 6, 12)
REACH_M = 0.3  # a desk-sized arm
INNER_LIMIT = 2.6  # rad, every joint but the base (which turns freely)
UNREACHABLE_SLACK_M = 1e-3  # an unreachable answer counts when within 1 mm of the true gap


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("ik", help="IK success rate and time per method; batch solves/s")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--targets", type=int, default=200,
                        help="reachable targets per arm (default %(default)s; half as many "
                             "unreachable)")
    parser.add_argument("--batch", type=int, default=10_000,
                        help="targets in the batch run (default %(default)s)")
    parser.add_argument("--seed", type=int, default=477,
                        help="seed of the random targets (default %(default)s)")
    parser.set_defaults(func=run)


def bench_arm(n: int) -> Arm:
    limits = [(-math.inf, math.inf)] + [(-INNER_LIMIT, INNER_LIMIT)] * (n - 1)
    return Arm.serial([REACH_M / n] * n, limits)


def start_pose(n: int) -> tuple[float, ...]:
    return (0.3,) * n


def reachable(arm: Arm, count: int, rng: np.random.Generator) -> np.ndarray:
    lo = np.maximum(arm.lower, -math.pi)
    hi = np.minimum(arm.upper, math.pi)
    return np.array([forward(arm, rng.uniform(lo, hi)).tips[-1] for _ in range(count)])


def unreachable(arm: Arm, count: int, rng: np.random.Generator) -> np.ndarray:
    angle = rng.uniform(-math.pi, math.pi, count)
    dist = rng.uniform(1.05, 2.0, count) * arm.reach
    return np.c_[dist * np.cos(angle), dist * np.sin(angle)]


def _time_calls(call: Callable[[Any], Any], args: Sequence[Any],
                out: list[float]) -> list[Any]:
    """call(a) for each a, each call timed (s, appended to out); the garbage collector is
    paused meanwhile, as timeit does."""
    results = []
    gc_was_on = gc.isenabled()
    gc.disable()
    try:
        for a in args:
            t0 = time.perf_counter()
            r = call(a)
            out.append(time.perf_counter() - t0)
            results.append(r)
    finally:
        if gc_was_on:
            gc.enable()
    return results


def _time_solves(problems: list[Problem], out: list[float]) -> list[Any]:
    """Each problem solved once, fresh (its one-off packing included), timed around the call
    (s, appended to out), after one untimed solve that loads the kernel and fills caches."""
    solve(replace(problems[0]))
    return _time_calls(solve, problems, out)


def _solves_us(problems: list[Problem]) -> tuple[list[Any], np.ndarray]:
    out: list[float] = []
    results = _time_solves(problems, out)
    return results, np.array(out) * 1e6


def single_rows(count: int, seed: int) -> list[dict[str, Any]]:
    rows = []
    for n in LINK_COUNTS:
        arm = bench_arm(n)
        rng = np.random.default_rng(seed + n)
        near = reachable(arm, count, rng)
        far = unreachable(arm, max(1, count // 2), rng)
        gap = np.hypot(far[:, 0], far[:, 1]) - arm.reach
        for method in METHODS:
            s = SolverSettings(method=method)
            make = [Problem(arm, start_pose(n), (Target(n - 1, (float(x), float(y))),), s)
                    for x, y in near]
            res, t = _solves_us(make)
            ok = np.array([r.status == "reached" for r in res])
            make_far = [Problem(arm, start_pose(n), (Target(n - 1, (float(x), float(y))),), s)
                        for x, y in far]
            res_far, t_far = _solves_us(make_far)
            ok_far = np.array([r.status == "unreachable"
                               and abs(r.error - g) <= UNREACHABLE_SLACK_M
                               for r, g in zip(res_far, gap, strict=True)])
            rows.append({
                "links": n, "method": method,
                "reached_pct": 100.0 * ok.mean(),
                "median_us": float(np.median(t)), "p95_us": float(np.percentile(t, 95)),
                "median_iterations": float(np.median([r.iterations for r in res])),
                "unreachable_ok_pct": 100.0 * ok_far.mean(),
                "unreachable_median_us": float(np.median(t_far)),
                "unreachable_p95_us": float(np.percentile(t_far, 95)),
            })
    return rows


def batch_rows(count: int, seed: int, repeats: int = 15) -> list[dict[str, Any]]:
    """Warm (kernel loaded, threads started), the median of `repeats` timed calls: one call
    over 10,000 targets takes a few ms, so on a shared box a single lost time slice moves one
    repeat by 2x; the median of many is what the machine gives when it is not preempted."""
    rows = []
    for n in LINK_COUNTS:
        arm = bench_arm(n)
        xy = reachable(arm, count, np.random.default_rng(seed + 100 + n))
        q0 = np.array(start_pose(n))
        solve_batch(arm, xy[:16], q0)  # warm up
        rates = []
        gc_was_on = gc.isenabled()
        gc.disable()
        try:
            for _ in range(repeats):
                t0 = time.perf_counter()
                out = solve_batch(arm, xy, q0)
                rates.append(count / (time.perf_counter() - t0))
        finally:
            if gc_was_on:
                gc.enable()
        rows.append({"links": n, "method": "dls", "targets": count,
                     "solves_per_s": float(np.median(rates)),
                     "reached_pct": 100.0 * float(np.mean(out.status == "reached"))})
    return rows


PEER_TARGETS = 100  # targets per arm for the roboticstoolbox comparison


def _rtb_chain(arm: Arm) -> Any:
    """The serial planar arm as roboticstoolbox's ETS (Rz, then tx by the link length), or None
    when roboticstoolbox-python is not installed."""
    try:
        import roboticstoolbox as rtb
    except ImportError:
        return None
    ets = rtb.ET.Rz()
    for i, length in enumerate(arm.lengths):
        if i:
            ets = ets * rtb.ET.Rz()
        ets = ets * rtb.ET.tx(float(length))
    return ets


def peer_rows(count: int, seed: int, rounds: int = 4) -> list[dict[str, Any]]:
    """armctl's single dls solve against roboticstoolbox's `ik_LM` on the same targets (x, y
    only: mask [1, 1, 0, 0, 0, 0]), each timed per call; median µs and the ratio.

    Each solver is timed in passes over all the targets (every call a fresh solve: neither
    keeps an answer), `rounds` passes each, after one warm-up pass each, in the order A B B A
    A B ...: the solver timed first would otherwise also be the one that meets a CPU whose
    clock is still rising after start-up. Without roboticstoolbox only armctl's row."""
    rows = []
    for n in LINK_COUNTS:
        arm = bench_arm(n)
        ets = _rtb_chain(arm)
        near = reachable(arm, count, np.random.default_rng(seed + 200 + n))
        problems = [Problem(arm, start_pose(n), (Target(n - 1, (float(x), float(y))),))
                    for x, y in near]
        solve(replace(problems[0]))  # load the kernel, fill caches
        solvers: list[tuple[Callable[[Any], Any], Sequence[Any]]] = [(solve, problems)]
        if ets is not None:
            q0 = np.array(start_pose(n))
            mask = np.array([1.0, 1.0, 0.0, 0.0, 0.0, 0.0])
            solvers.append((partial(ets.ik_LM, q0=q0, mask=mask, tol=1e-8), _peer_goals(near)))
        times: list[list[float]] = [[] for _ in solvers]
        answers = [_time_calls(call, args, []) for call, args in solvers]  # the warm-up
        for k in range(rounds):
            for i in (range(len(solvers)) if k % 2 == 0 else reversed(range(len(solvers)))):
                _time_calls(*solvers[i], times[i])
        row: dict[str, Any] = {"links": n, "armctl_median_us": float(np.median(times[0])) * 1e6,
                               "armctl_reached_pct": 100.0 * float(np.mean(
                                   [r.status == "reached" for r in answers[0]]))}
        if ets is not None:
            row["rtb_ik_LM_median_us"] = float(np.median(times[1])) * 1e6
            row["rtb_reached_pct"] = 100.0 * float(np.mean(
                [_peer_reached(arm, sol[0], goal)
                 for sol, goal in zip(answers[1], solvers[1][1], strict=True)]))
            row["speedup"] = row["rtb_ik_LM_median_us"] / row["armctl_median_us"]
        rows.append(row)
    return rows


def _peer_goals(xy: np.ndarray) -> list[np.ndarray]:
    from spatialmath import SE3  # installed with roboticstoolbox

    return [SE3(float(x), float(y), 0.0).A for x, y in xy]


def _peer_reached(arm: Arm, q: Any, goal: np.ndarray) -> bool:
    tip = forward(arm, np.asarray(q, dtype=float)).tips[-1]
    return math.hypot(tip[0] - goal[0, 3], tip[1] - goal[1, 3]) <= 1e-4


def numpy_batch_dls(arm: Arm, xy: np.ndarray, q0: np.ndarray, settings: SolverSettings,
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The plain numpy batch: every row one DLS step (Buss 2004, eq. 11, λ = damping, error
    clamped to D_max, step scaled to max_step, clipped to the limits) per vectorised
    iteration until all rows are within tolerance or out of iterations: (q, error)."""
    count = xy.shape[0]
    q = np.tile(np.asarray(q0, dtype=float), (count, 1))
    lam2 = settings.damping ** 2
    err = np.full(count, np.inf)
    for _ in range(settings.max_iterations):
        angles = np.cumsum(q, axis=1)
        px = arm.base[0] + np.cumsum(arm.lengths * np.cos(angles), axis=1)
        py = arm.base[1] + np.cumsum(arm.lengths * np.sin(angles), axis=1)
        e = xy - np.c_[px[:, -1], py[:, -1]]
        err = np.hypot(e[:, 0], e[:, 1])
        if np.all(err <= settings.tolerance):
            break
        e *= np.minimum(1.0, settings.max_error / np.maximum(err, 1e-300))[:, None]
        sx = np.c_[np.full(count, arm.base[0]), px[:, :-1]]
        sy = np.c_[np.full(count, arm.base[1]), py[:, :-1]]
        jx, jy = -(py[:, -1:] - sy), px[:, -1:] - sx
        a11 = (jx * jx).sum(1) + lam2
        a12 = (jx * jy).sum(1)
        a22 = (jy * jy).sum(1) + lam2
        det = a11 * a22 - a12 * a12
        y0 = (a22 * e[:, 0] - a12 * e[:, 1]) / det
        y1 = (a11 * e[:, 1] - a12 * e[:, 0]) / det
        dq = jx * y0[:, None] + jy * y1[:, None]
        big = np.abs(dq).max(axis=1)
        dq *= np.minimum(1.0, settings.max_step / np.maximum(big, 1e-300))[:, None]
        q = np.clip(q + dq, arm.lower, arm.upper)
    return q, err


def numpy_batch_rows(count: int, seed: int, links: tuple[int, ...] = (3, 6),
                     repeats: int = 3) -> list[dict[str, Any]]:
    """`solve_batch` against `numpy_batch_dls` on the same targets: solves/s (median of
    `repeats` calls each) and the ratio."""
    rows = []
    settings = SolverSettings()
    for n in links:
        arm = bench_arm(n)
        xy = reachable(arm, count, np.random.default_rng(seed + 300 + n))
        q0 = np.array(start_pose(n))
        solve_batch(arm, xy[:16], q0)
        ours, theirs = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            out = solve_batch(arm, xy, q0)
            ours.append(count / (time.perf_counter() - t0))
            t0 = time.perf_counter()
            _, err = numpy_batch_dls(arm, xy, q0, settings)
            theirs.append(count / (time.perf_counter() - t0))
        rows.append({"links": n, "targets": count,
                     "armctl_solves_per_s": float(np.median(ours)),
                     "armctl_reached_pct": 100.0 * float(np.mean(out.status == "reached")),
                     "numpy_solves_per_s": float(np.median(theirs)),
                     "numpy_reached_pct": 100.0 * float(np.mean(err <= settings.tolerance)),
                     "speedup": float(np.median(ours) / np.median(theirs))})
    return rows


def constraint_row(calls: int, seed: int) -> dict[str, Any]:
    """One iteration of the control loop's constrained step (`avoidance.fast.ConstrainedStep`:
    the compiled step, the damper rows, DAQP when a damper binds, the true-distance check) on
    an 8-link chain among 4 circles, from random collision-free poses toward random targets;
    the medians of the calls that solved the QP and of those that did not, too."""
    from armctl.kinematics.avoidance.fast import ConstrainedStep
    from armctl.kinematics.clearance import clearance_at, geometry
    from armctl.kinematics.obstacles import Circle

    n = 8
    arm = bench_arm(n)
    obstacles = (Circle((0.15, 0.1), 0.03), Circle((-0.1, 0.15), 0.03),
                 Circle((0.05, -0.2), 0.04), Circle((-0.2, -0.05), 0.03))
    settings = replace(SolverSettings(margin=0.01), max_iterations=1)
    geo = geometry(arm, obstacles)
    step = ConstrainedStep(geo, settings)
    rng = np.random.default_rng(seed)
    lo, hi = np.maximum(arm.lower, -math.pi), np.minimum(arm.upper, math.pi)
    cases = []
    while len(cases) < calls:
        q = rng.uniform(lo, hi)
        if clearance_at(geo, q) > settings.margin:
            goal = reachable(arm, 1, rng)[0]
            cases.append((q, (Target(n - 1, (float(goal[0]), float(goal[1]))),)))
    step(*cases[0])  # warm up
    times, with_qp = [], []
    for q, targets in cases:
        solves = step.filt.qp_solves
        t0 = time.perf_counter()
        step(q, targets)
        times.append(time.perf_counter() - t0)
        with_qp.append(step.filt.qp_solves > solves)
    qp = np.array(with_qp)
    us = np.array(times) * 1e6
    return {"links": n, "circles": len(obstacles), "calls": calls,
            "median_us": float(np.median(us)),
            "p95_us": float(np.percentile(us, 95)),
            "qp_pct": 100.0 * float(qp.mean()),
            # the two kinds of call: a damper binds (DAQP runs), or the task step is kept
            "qp_median_us": float(np.median(us[qp])) if qp.any() else None,
            "no_qp_median_us": float(np.median(us[~qp])) if not qp.all() else None}


def format_report(single: list[dict[str, Any]], batch: list[dict[str, Any]],
                  peers: list[dict[str, Any]] | None = None,
                  numpy_batch: list[dict[str, Any]] | None = None,
                  constraint: dict[str, Any] | None = None) -> str:
    head = (f"{'links':>5}  {'method':<9}  {'reached':>7}  {'median':>9}  {'p95':>9}  "
            f"{'iters':>5}  {'unreach ok':>10}  {'median':>9}  {'p95':>9}")
    lines = ["single solves (armctl.solve, one problem per call; times in µs)", head]
    for r in single:
        lines.append(
            f"{r['links']:>5}  {r['method']:<9}  {r['reached_pct']:>6.1f}%  "
            f"{r['median_us']:>9.1f}  {r['p95_us']:>9.1f}  {r['median_iterations']:>5.0f}  "
            f"{r['unreachable_ok_pct']:>9.1f}%  {r['unreachable_median_us']:>9.1f}  "
            f"{r['unreachable_p95_us']:>9.1f}")
    lines += ["", "batch (armctl.solve_batch, dls)",
              f"{'links':>5}  {'targets':>7}  {'solves/s':>12}  {'reached':>7}"]
    for r in batch:
        lines.append(f"{r['links']:>5}  {r['targets']:>7}  {r['solves_per_s']:>12,.0f}  "
                     f"{r['reached_pct']:>6.1f}%")
    if peers:
        lines += ["", "single dls solve vs roboticstoolbox ik_LM (same targets; µs, median)"]
        for r in peers:
            if "rtb_ik_LM_median_us" in r:
                lines.append(f"{r['links']:>5}  armctl {r['armctl_median_us']:>8.1f}  "
                             f"ik_LM {r['rtb_ik_LM_median_us']:>8.1f} "
                             f"({r['rtb_reached_pct']:.0f}% reached)  {r['speedup']:>5.1f}x")
            else:
                lines.append(f"{r['links']:>5}  armctl {r['armctl_median_us']:>8.1f}  "
                             "ik_LM: roboticstoolbox-python is not installed")
    if numpy_batch:
        lines += ["", "batch vs plain numpy batch DLS (solves/s)"]
        for r in numpy_batch:
            lines.append(f"{r['links']:>5}  armctl {r['armctl_solves_per_s']:>12,.0f}  numpy "
                         f"{r['numpy_solves_per_s']:>10,.0f} ({r['numpy_reached_pct']:.0f}% "
                         f"reached)  {r['speedup']:>5.1f}x")
    if constraint:
        c = constraint
        split = ", ".join(f"{name} {c[key]:.1f}" for name, key in
                          (("with the QP", "qp_median_us"), ("without", "no_qp_median_us"))
                          if c.get(key) is not None)
        lines += ["", f"one constrained step ({c['links']} links, {c['circles']} circles; "
                  f"the QP in {c['qp_pct']:.0f}% of calls): median {c['median_us']:.1f} µs, "
                  f"p95 {c['p95_us']:.1f} µs" + (f" ({split} µs)" if split else "")]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from armctl.errors import InputError

    if args.targets < 1 or args.batch < 1:
        raise InputError("--targets and --batch must be at least 1")
    single = single_rows(args.targets, args.seed)
    batch = batch_rows(args.batch, args.seed)
    peers = peer_rows(min(args.targets, PEER_TARGETS), args.seed)
    numpy_batch = numpy_batch_rows(args.batch, args.seed)
    constraint = constraint_row(max(50, args.targets), args.seed)
    if args.json:
        print(json.dumps({"single": single, "batch": batch, "peers": peers,
                          "numpy_batch": numpy_batch, "constraint_step": constraint}))
    else:
        print(format_report(single, batch, peers, numpy_batch, constraint))
    return 0
