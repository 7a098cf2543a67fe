"""Many position targets for one arm in one call, in parallel.

A dls solve for the last tip of a serial chain starts from an analytic seed per target
(`ik.batch_kernel`, chunks shared out to threads): most reachable rows are exact at the seed,
the rest are refined by the same dls loop as single solves. Other cases (another link, a tree,
`transpose`) run the unseeded kernel (`kernel.kernel_solve_many`, on threads), each row the same
as `solve_free` gives for that target alone.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from armctl.errors import InputError
from armctl.kinematics.free import distance_bound, solve_free
from armctl.kinematics.ik.loop import IKRun, iterate
from armctl.kinematics.ik.two_link import _near, elbow_branches
from armctl.kinematics.model import Arm
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.targets import Target, wrap_angle


class BatchResult(NamedTuple):
    """Row i answers target i: status (reached | unreachable | stalled), q (N×n), the tip's
    error (m) and the iterations used."""

    status: np.ndarray
    q: np.ndarray
    error: np.ndarray
    iterations: np.ndarray


def seeded(arm: Arm, settings: SolverSettings, tip: int) -> bool:
    """Whether `solve_batch` seeds: dls, a serial chain of two or more links, its last tip."""
    return settings.method == "dls" and arm.is_serial and arm.n >= 2 and tip == arm.n - 1


def solve_batch(arm: Arm, targets: np.ndarray, q0: np.ndarray,
                settings: SolverSettings | None = None, link: int = -1,
                compiled: bool | None = None) -> BatchResult:
    """Solve IK for the tip of `link` at each row of `targets` (N×2, metres) from `q0` (n, or
    N×n for one start per target).

    With dls on a serial chain's last tip each row is seeded per target (the two-link closed
    form of `ik.batch_kernel`), then refined by the dls loop to tolerance or rest; a row the
    refine leaves farther away than the geometry forces is solved again from q0 like a single
    `solve`, and the better answer kept. Statuses mean what they mean for `solve`: `reached`
    is within tolerance, `unreachable` is at rest stretched toward the target with the distance
    left. Where the arm is redundant a row's q may differ from a single `solve` from q0 (both
    within tolerance), and `iterations` may be 0 (the seed was exact). Otherwise (another
    link, a tree, transpose, pinv, sdls) every row is the single solve from q0.
    `compiled=False` runs the numpy reference of the same algorithm.
    """
    from armctl.kinematics.ik import batch_kernel, kernel

    settings = settings or SolverSettings()
    xy = np.ascontiguousarray(targets, dtype=float)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise InputError(f"targets must be an N×2 array of positions, got shape {xy.shape}")
    if not np.all(np.isfinite(xy)):
        raise InputError("targets must be finite numbers")
    count = xy.shape[0]
    starts = np.asarray(q0, dtype=float)
    if starts.shape not in ((arm.n,), (count, arm.n)):
        raise InputError(f"q0 must have shape ({arm.n},) or ({count}, {arm.n}), "
                         f"got {starts.shape}")
    starts = np.ascontiguousarray(np.broadcast_to(starts, (count, arm.n)))
    if not np.all(np.isfinite(starts)):
        raise InputError("q0 must be finite numbers")
    tip = link % arm.n
    if compiled is None:
        compiled = kernel.supports(settings)
    if compiled and seeded(arm, settings, tip):
        codes, q, error, iterations = batch_kernel.solve_many_seeded(
            kernel.arm_geometry(arm), xy, kernel.cached_params(arm, settings), starts)
        return BatchResult(np.asarray(kernel.STATUS_NAMES)[codes], q, error, iterations)
    if compiled:
        codes, q, error, iterations = kernel.kernel_solve_many(arm, xy, tip, starts, settings)
        return BatchResult(np.asarray(kernel.STATUS_NAMES)[codes], q, error, iterations)
    if seeded(arm, settings, tip):
        runs = [_seeded_reference(arm, starts[i], (float(xy[i, 0]), float(xy[i, 1])), settings)
                for i in range(count)]
    else:
        runs = [solve_free(arm, starts[i], [Target(tip, (float(xy[i, 0]), float(xy[i, 1])))],
                           settings, compiled=False) for i in range(count)]
    return BatchResult(np.array([r.status for r in runs]), np.array([r.q for r in runs]),
                       np.array([r.error for r in runs]),
                       np.array([r.iterations for r in runs], dtype=np.int64))


def seed_reference(arm: Arm, q0: np.ndarray, target: tuple[float, float]) -> np.ndarray:
    """The seed of `batch_kernel.seed_chain`, written on `two_link.elbow_branches` in numpy:
    the reference the compiled seed is tested against."""
    from armctl.kinematics.ik.batch_kernel import _split

    n = arm.n
    m, h = _split(n)
    lengths = arm.lengths
    seg_a, seg_b = float(lengths[:h].sum()), float(lengths[h:m].sum())
    last = float(lengths[-1]) if m < n else 0.0
    dx, dy = target[0] - arm.base[0], target[1] - arm.base[1]
    aim = math.atan2(dy, dx)
    phis = [aim]
    if m < n:
        dist = math.hypot(dx, dy)
        turn = 0.0
        if dist * last > 0.0:
            cos_turn = (dist**2 + last**2 - seg_a**2 - seg_b**2) / (2.0 * dist * last)
            turn = math.acos(min(1.0, max(-1.0, cos_turn)))
        phis += [aim + turn, aim - turn, float(np.sum(q0))]
    first_elbow = 0 if q0[h] >= 0.0 else 1  # elbow_branches lists θ₂ >= 0 first
    candidates = []
    for phi in phis:
        wx, wy = dx - last * math.cos(phi), dy - last * math.sin(phi)
        branches = elbow_branches(seg_a, seg_b, wx, wy)
        exact = abs(seg_a - seg_b) <= math.hypot(wx, wy) <= seg_a + seg_b
        pair = branches if len(branches) == 2 else branches * 2
        for t1, t2 in (pair[first_elbow], pair[1 - first_elbow]):
            raw = np.zeros(n)
            raw[0], raw[h] = t1, t2
            if m < n:
                raw[-1] = phi - t1 - t2
            candidates.append((raw, exact))
    for raw, exact in candidates:
        near = [_near(float(raw[j]), float(q0[j]), float(arm.lower[j]), float(arm.upper[j]))
                for j in range(n)]
        if exact and all(a is not None for a in near):
            return np.array(near)
    raw = candidates[0][0]
    near = [_near(float(raw[j]), float(q0[j]), float(arm.lower[j]), float(arm.upper[j]))
            for j in range(n)]
    return np.array([a if a is not None else
                     min(max(q0[j] + wrap_angle(raw[j] - q0[j]), arm.lower[j]), arm.upper[j])
                     for j, a in enumerate(near)])


def _seeded_reference(arm: Arm, q0: np.ndarray, target: tuple[float, float],
                      settings: SolverSettings):
    """One row of the seeded batch in the numpy loop: seed, iterate, and the unseeded solve
    from q0 when the seeded run is left farther away than the geometry forces."""

    goal = [Target(arm.n - 1, target)]
    run = iterate(arm, seed_reference(arm, q0, target), goal, settings, compiled=False)
    if run.status == "reached" or run.error <= distance_bound(arm, goal[0]) + settings.tolerance:
        return run
    alt = solve_free(arm, q0, goal, settings, compiled=False)
    best = alt if alt.error < run.error else run
    return IKRun(best.status, best.q, best.error, run.iterations + alt.iterations, None)
