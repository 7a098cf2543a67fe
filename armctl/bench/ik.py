"""`armctl bench ik`: IK success and speed per method on serial arms of 3, 6 and 12 links.

Seeded random targets: reachable ones are tips of random poses inside the limits; unreachable
ones lie 5–100 % beyond the stretched arm, where the true distance left is |target| − reach.
Single solves go through the public API (`armctl.solve(problem)`), timed per call; the batch
mode times `armctl.solve_batch` over many targets for one arm.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import time
from dataclasses import replace
from typing import Any

import numpy as np

from armctl.kinematics.fk import forward
from armctl.kinematics.ik.batch import solve_batch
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


def _time_solves(problems: list[Problem]) -> tuple[list[Any], np.ndarray]:
    """Each problem solved once, fresh (its one-off packing included), timed around the call;
    the garbage collector is paused meanwhile, as timeit does."""
    solve(replace(problems[0]))  # warm up: load the kernel, fill caches
    results, times = [], []
    gc_was_on = gc.isenabled()
    gc.disable()
    try:
        for p in problems:
            t0 = time.perf_counter()
            r = solve(p)
            times.append(time.perf_counter() - t0)
            results.append(r)
    finally:
        if gc_was_on:
            gc.enable()
    return results, np.array(times) * 1e6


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
            res, t = _time_solves(make)
            ok = np.array([r.status == "reached" for r in res])
            make_far = [Problem(arm, start_pose(n), (Target(n - 1, (float(x), float(y))),), s)
                        for x, y in far]
            res_far, t_far = _time_solves(make_far)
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


def format_report(single: list[dict[str, Any]], batch: list[dict[str, Any]]) -> str:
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
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from armctl.errors import InputError

    if args.targets < 1 or args.batch < 1:
        raise InputError("--targets and --batch must be at least 1")
    single = single_rows(args.targets, args.seed)
    batch = batch_rows(args.batch, args.seed)
    if args.json:
        print(json.dumps({"single": single, "batch": batch}))
    else:
        print(format_report(single, batch))
    return 0
