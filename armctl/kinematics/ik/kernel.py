"""Compiled solves on the one iteration of `ik.step`: a single solve with the swung-start retry
of `armctl.kinematics.solve.solve_free` (`kernel_solve`), the same for one position target with
its packing done in numba (`_solve_tip`, what `solve()` calls for a lone tip target), and many
tip targets at once (`kernel_solve_many`).

Nothing here iterates by itself: every solve is `step.run`, the loop of `step.propose`. The
numpy loop (`ik.loop.iterate(compiled=False)`) is the oracle the tests compare it with, iterate
for iterate, for every method.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import lru_cache
from typing import NamedTuple

import numba
import numpy as np

from armctl.kinematics.ik import step
from armctl.kinematics.ik.loop import IKRun
from armctl.kinematics.ik.step import STATUS_NAMES, ArmArrays, pack_targets, run, supports
from armctl.kinematics.ik.threads import run_rows
from armctl.kinematics.jit import njit
from armctl.kinematics.model import Arm
from armctl.kinematics.numeric import NO_REFCOUNT, chain_length, forward, root_of, wrap
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.targets import Target

__all__ = ["KERNEL_METHODS", "STATUS_NAMES", "TipPlan", "arm_geometry", "cached_params",
           "kernel_params", "kernel_solve", "kernel_solve_many", "no_path", "pack_targets",
           "solve_one_compiled", "supports", "task_rows", "tip_plan", "workspace_size"]

KERNEL_METHODS = step.METHODS


def arm_geometry(arm: Arm) -> ArmArrays:
    """The arm as the kernels read it (`step.ArmArrays`)."""
    return step.arm_arrays(arm)


def kernel_params(arm: Arm, settings: SolverSettings) -> np.ndarray:
    return step.pack_params(arm.base, settings)


def cached_params(arm: Arm, settings: SolverSettings) -> np.ndarray:
    """`kernel_params`, built once per (base, settings) by an lru_cache; never written."""
    return step.params(arm.base, settings)


_NO_PATH: dict[int, np.ndarray] = {}


def no_path(n: int) -> np.ndarray:
    """The empty path array that tells the kernel not to record (shared, never written)."""
    path = _NO_PATH.get(n)
    if path is None:
        path = _NO_PATH[n] = np.empty((0, n))
    return path


def task_rows(targets: tuple[Target, ...]) -> int:
    return sum(t.rows for t in targets)


def workspace_size(n: int, m: int) -> int:
    return step.work_size(n, m)


@njit(nogil=True, **NO_REFCOUNT)
def _solve_one(parents, lengths, lower, upper, tgt, prm, q0, path, q, ws):
    """`step.run`, then the swung retry of `solve.solve_free`: a lone position target left (at
    rest or stalled) farther than the arm's stretched length forces is tried again with the
    target's root joint turned toward it. Returns (status, worst, iterations, path rows).
    The arm comes as its four arrays, not as an `ArmArrays` tuple: numba's dispatcher types a
    tuple argument in Python (~2 µs a call), an array in C. The retry's arrays are rows of ws
    (`step.R_SEED`…), so nothing is allocated."""
    status, worst, k = run(parents, lengths, lower, upper, tgt, prm, q0, path, step.ROW[0], q, ws)
    if status == 0 or tgt.shape[0] != 1 or tgt[0, step.T_HAS_ORI] != 0.0:
        return status, worst, k, k + 1
    n = q0.shape[0]
    link = int(tgt[0, step.T_LINK])
    bx = prm[step.P_BASEX]
    by = prm[step.P_BASEY]
    gx = tgt[0, step.T_X] - bx
    gy = tgt[0, step.T_Y] - by
    bound = max(0.0, math.hypot(gx, gy) - chain_length(parents, lengths, link,
                                                       ws[step.R_RETRY, :n]))
    if worst <= bound + prm[step.P_TOL]:
        return status, worst, k, k + 1
    starts, tips, angles = step.views(ws, n, 2)[:3]  # the run's pose is no longer needed
    forward(parents, lengths, bx, by, q0, starts, tips, angles)
    tx = tips[link, 0] - bx
    ty = tips[link, 1] - by
    if math.hypot(tx, ty) < 1e-12:
        return status, worst, k, k + 1
    turn = wrap(math.atan2(gy, gx) - math.atan2(ty, tx))
    root = root_of(parents, link)
    seed = ws[step.R_SEED, :n]
    for j in range(n):
        seed[j] = q0[j]
    seed[root] = min(max(q0[root] + turn, lower[root]), upper[root])
    if abs(seed[root] - q0[root]) < 1e-9:
        return status, worst, k, k + 1
    q_retry = ws[step.R_RETRY, :n]
    keep = ws[step.R_KEEP, :n]
    if path.shape[0] > 0:
        for j in range(n):
            keep[j] = path[0, j]
    s2, w2, k2 = run(parents, lengths, lower, upper, tgt, prm, seed, path, step.ROW[1], q_retry, ws)
    if w2 >= worst:
        if path.shape[0] > 0:  # the first run's path was overwritten: run it again
            run(parents, lengths, lower, upper, tgt, prm, q0, path, step.ROW[0], q, ws)
        return status, worst, k, k + 1
    if path.shape[0] > 0:
        for j in range(n):
            path[0, j] = keep[j]
    for j in range(n):
        q[j] = q_retry[j]
    return s2, w2, k + k2, k2 + 2


_warmed: set[tuple[str, bool]] = set()  # (kernel, params writable) loaded by a tiny solve


def _warm_params(settings: SolverSettings) -> tuple[Arm, np.ndarray]:
    """A one-link arm and the parameters of `settings`' method for it: writable for dls and
    transpose, read-only for pinv and sdls (`step.pack_params`), so that a warm-up loads the
    specialisation the caller will use, and only that one (pinv's costs seconds to compile)."""
    arm = Arm.serial([1.0])
    return arm, cached_params(arm, SolverSettings(method=settings.method))


def solve_one_compiled(settings: SolverSettings | None = None,
                       ) -> Callable[..., tuple[int, float, int, int]]:
    """The compiled single solve, for callers that pack their arrays once (solve()); loaded
    (from numba's cache, or compiled) by a tiny solve on first use for `settings`' method, so
    that the first timed solve measures solving, not loading."""
    arm, prm = _warm_params(settings or SolverSettings())
    key = ("one", bool(prm.flags.writeable))
    if key not in _warmed:
        _solve_one(*arm_geometry(arm), np.array([[0.0, 0.5, 0.5, 0.0, 0.0, 0.0]]), prm,
                   np.zeros(1), no_path(1), np.empty(1), np.empty(workspace_size(1, 2)))
        _warmed.add(key)
    return _solve_one


@njit(nogil=True)
def _solve_tip(parents, plan, q, link, x, y):
    """`_solve_one` for one position target, the tip of `link` at (x, y), without a path, from
    the start in q, which gets the answer. What a caller would pack in Python (the target row,
    the scratch) is packed here, in one allocation, and the parameters and the arm's float
    arrays are read from one array (`tip_plan`): numba's dispatch types three arrays and three
    numbers. Returns (status, worst, iterations)."""
    n = q.shape[0]
    prm = plan[:step.N_PARAMS]
    lengths = plan[step.N_PARAMS:step.N_PARAMS + n]
    lower = plan[step.N_PARAMS + n:step.N_PARAMS + 2 * n]
    upper = plan[step.N_PARAMS + 2 * n:step.N_PARAMS + 3 * n]
    rows, width = step.work_size_jit(n, 2)
    buf = np.empty((rows + 1, max(width, step.T_COLS)))  # the scratch, then the target's row
    ws = buf[:rows]
    tgt = buf[rows:]
    for c in range(tgt.shape[1]):
        tgt[0, c] = 0.0
    tgt[0, step.T_LINK] = link
    tgt[0, step.T_X] = x
    tgt[0, step.T_Y] = y
    q0 = ws[step.R_Q0, :n]
    for j in range(n):
        q0[j] = q[j]
    status, worst, k, _ = _solve_one(parents, lengths, lower, upper, tgt, prm, q0, buf[:0], q,
                                     ws)
    return status, worst, k


class TipPlan(NamedTuple):
    """What `_solve_tip` reads for one arm and settings: the compiled solve, the arm's parents
    and `plan` = [`step.pack_params` | lengths | lower | upper]."""

    solve: Callable[..., tuple[int, float, int]]
    parents: np.ndarray
    plan: np.ndarray


@lru_cache(maxsize=64)
def tip_plan(arm: Arm, settings: SolverSettings) -> TipPlan | None:
    """The `TipPlan` of (arm, settings), built once per pair; None when the kernel has not the
    method. Its `solve` is `_solve_tip`'s compiled overload for exactly these argument types
    (numba's `Dispatcher.compile`: loaded from the cache, or compiled, now, so that no timed
    solve measures loading), called without the dispatcher's per-call type matching: a sixth
    of a 3-link solve. The types are fixed here: parents and plan as given, q a C-contiguous
    float64 vector, link an int, x and y floats (what `solve._lone_tip` passes). The plan is
    read-only when the parameters are (pinv, sdls: `svd_methods.method_code` specialises on
    that)."""
    if not supports(settings):
        return None
    plan = _plan(arm, step.pack_params(arm.base, settings))
    sig = tuple(numba.typeof(a) for a in (arm.parents, plan, np.zeros(arm.n), 0, 0.5, 0.5))
    return TipPlan(_solve_tip.compile(sig), arm.parents, plan)


def _plan(arm: Arm, prm: np.ndarray) -> np.ndarray:
    """[params | lengths | lower | upper], read-only when prm is."""
    plan = np.concatenate([prm, arm.lengths, arm.lower, arm.upper])
    plan.flags.writeable = bool(prm.flags.writeable)
    return plan


def kernel_solve(arm: Arm, q0: np.ndarray, targets: tuple[Target, ...],
                 settings: SolverSettings, record_path: bool = False,
                 params: np.ndarray | None = None,
                 packed: np.ndarray | None = None) -> IKRun:
    """`solve_free` (no step filter) through the kernel; holds must already be resolved."""
    n = arm.n
    path = np.empty((settings.max_iterations + 2, n)) if record_path else no_path(n)
    q = np.empty(n)
    tgt = pack_targets(targets) if packed is None else packed
    ws = np.empty(workspace_size(n, task_rows(targets)))
    code, worst, k, rows = solve_one_compiled(settings)(
        *arm_geometry(arm), tgt, cached_params(arm, settings) if params is None else params,
        np.ascontiguousarray(q0, dtype=float), path, q, ws)
    return IKRun(STATUS_NAMES[code], q, worst, k, path[:rows].copy() if record_path else None)


@njit(nogil=True)
def _solve_rows(geo, tgt_xy, link, prm, q0, q_out, status, error, iterations, lo, hi):
    """Rows [lo, hi): one position target for the tip of `link` each, `_solve_one` from q0[i];
    scratch allocated once per call, each row writes only its own outputs."""
    parents, lengths, lower, upper = geo
    n = q0.shape[1]
    no_rec = np.empty((0, n))
    ws = np.empty(step.work_size_jit(n, 2))
    tgt = np.zeros((1, step.T_COLS))
    tgt[0, step.T_LINK] = link
    for i in range(lo, hi):
        tgt[0, step.T_X] = tgt_xy[i, 0]
        tgt[0, step.T_Y] = tgt_xy[i, 1]
        s, w, k, _ = _solve_one(parents, lengths, lower, upper, tgt, prm, q0[i], no_rec,
                                q_out[i], ws)
        status[i] = s
        error[i] = w
        iterations[i] = k


def kernel_solve_many(arm: Arm, xy: np.ndarray, link: int, q0: np.ndarray,
                      settings: SolverSettings) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                         np.ndarray]:
    """Many position targets for one link tip, on threads: (status codes, q, error, iters)."""
    count = xy.shape[0]
    q_out = np.empty((count, arm.n))
    status = np.empty(count, dtype=np.int64)
    error = np.empty(count)
    iterations = np.empty(count, dtype=np.int64)
    geo, prm = arm_geometry(arm), cached_params(arm, settings)
    xy = np.ascontiguousarray(xy, dtype=float)
    q0 = np.ascontiguousarray(q0, dtype=float)
    run_rows(lambda lo, hi: _solve_rows(geo, xy, link, prm, q0, q_out, status, error,
                                        iterations, lo, hi), count, min_chunk=16)
    return status, q_out, error, iterations
