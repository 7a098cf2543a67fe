"""Clearance as a hard constraint on every iterate: velocity dampers in a small dense QP.

For every pair k (a link and an obstacle, or two links) with gap d_k and gradient g_k = ∂d_k/∂q,
the step Δq must satisfy the discrete velocity damper (Faverjon & Tournassoud 1987)

    g_k · Δq  >=  −ξ (d_k − d_a)            d_a = solver.margin + 1 mm (a buffer, see BUFFER)

so one iteration closes at most a fraction ξ of the gap above the aim, and a pair already inside
it (an obstacle moved in) must open again. With the joint limits and the max step as box bounds:
when the method's own step Δq_task satisfies every damper it is taken unchanged; otherwise the
step is the damped least-squares QP (Buss 2004, eq. 10, with the dampers added)

    min ½ ‖J Δq − e‖² + ½ λ² ‖Δq‖²   subject to the dampers and the box.

Its objective does not depend on the loop's adaptive λ, so Δq = 0 exactly where the task error
is stationary on the obstacle (Jᵀe = −ν g, the constrained optimum), and the arm rests there.
Locked tips (holds) are equality rows J_h Δq = e_h. The linearised dampers are not trusted
alone: the step is checked against the TRUE distances at q + Δq and halved until no pair ends
below min(margin, d_k) (so no slow creep into an obstacle over many small steps), and at rest the
steps shrink geometrically to zero (no chatter).

One call of the filter is one compiled pass (`_dampers`: the box, every pair's gap, each row
that can bind written once into buffers the filter keeps, and when no damper binds the true
check too), then only when a damper binds (or a tip is locked) the QP and one more compiled call
(`_checked`). The control loop runs this every cycle, so nothing is allocated per call but the
Hessian and what DAQP returns.

The QP library is DAQP (Arnström, Bemporad & Axehill 2022, a dual active-set solver for small
dense QPs): it takes two-sided bounds and simple bounds natively, warm-free solves of this size
(8 joints, ~25 damper rows) take 4–10 µs through its Python binding, and it is maintained with
wheels for every platform.
quadprog (Goldfarb–Idnani) would work too but needs equality/inequality rows stacked by hand and
has no simple-bound form.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import daqp
import numpy as np

from armctl.kinematics.clearance import Geometry, clearance_at
from armctl.kinematics.ik.loop import StepContext
from armctl.kinematics.jit import njit
from armctl.kinematics.numeric import pair_gap, pair_gradient, pose, self_gap_bound
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.targets import Target

_INF = 1e30
SHRINKS = 6  # halvings of a step whose true distances violate the floor before it becomes 0
# The dampers aim this far above the margin (m, or a tenth of the margin if larger): a step that
# slides along an obstacle loses a little clearance to curvature (second order), and without the
# buffer the true-distance check would halve every sliding step until the arm stalls.
BUFFER = 1e-3
_SLACK = 1e-9  # metres of round-off a true distance may lose
# Arms with more links than this give a damper row to a self pair (two links) only within two
# link lengths (their longest) of the aim: on a long arm every pair "can bind" inside the step
# box, and n²/2 rows of n columns would not fit in memory. The true-distance check still guards
# every pair, near or far.
SELF_ROWS_ALL = 64
_EQUALITY = 5  # DAQP's constraint sense for an equality row


@njit
def _checked(parents, lengths, base, radii, q, dq, lo, hi, clip, kinds, shapes, pair_link,
             pair_other, pair_obstacle, pair_end, before, margin):
    """The true-distance check of every step: dq (in place; with `clip` first clipped to the
    box lo..hi) times the largest of 1, 1/2, 1/4, ... (SHRINKS halvings, else 0) such that
    every pair's TRUE gap at q + s·dq stays >= min(margin, its gap `before`). False, dq
    untouched, when dq is not finite and was to be clipped (a QP's failed solution)."""
    n = q.shape[0]
    if clip:
        for c in range(n):
            if not math.isfinite(dq[c]):
                return False
        for c in range(n):
            dq[c] = min(max(dq[c], lo[c]), hi[c])
    moving = False
    for c in range(n):
        moving = moving or dq[c] != 0.0
    if not moving:
        return True
    q_try = np.empty(n)
    s = 1.0
    for _ in range(SHRINKS + 1):
        for c in range(n):
            q_try[c] = q[c] + s * dq[c]
        starts, tips = pose(parents, lengths, base, q_try)
        ok = True
        for k in range(pair_link.shape[0]):
            floor = min(before[k], margin) - _SLACK
            if pair_other[k] >= 0 and self_gap_bound(k, starts, tips, radii, pair_link,
                                                     pair_other) >= floor:
                continue  # clear by the cheap bound
            gap = pair_gap(k, starts, tips, radii, kinds, shapes, pair_link, pair_other,
                           pair_obstacle, pair_end)[0]
            if gap < floor:
                ok = False
                break
        if ok:
            break
        s *= 0.5
    else:
        s = 0.0
    for c in range(n):
        dq[c] = dq[c] * s
    return True


@njit
def _dampers(parents, lengths, base, radii, lower, upper, q, dq_task, max_step, kinds, shapes,
             pair_link, pair_other, pair_obstacle, pair_end, aim, gain, self_band, margin,
             qp_anyway, lo, hi, dq, dist, rows, bl, bu, g):
    """The filter's compiled part before the QP, into the caller's buffers (nothing allocated
    but the pose): the box lo <= Δq <= hi (the joint limits and max_step) and the task step
    clipped to it (dq); every pair's gap (dist; for a self pair far from touching, a lower
    bound of it, which is all `_checked` needs); and the damper rows g·Δq >= −ξ(d − d_a)
    that can bind inside the box (rows, one per such pair, with DAQP's bounds: bl/bu = the box,
    then the dampers' right-hand sides and +inf).

    Returns (r, qp): r the number of rows, or −r when `rows` has fewer than r (grow it and call
    again); qp whether the QP must run (the clipped task step violates a damper, or
    `qp_anyway`: the holds' equality rows). Without the QP, dq is the step, already checked
    against the true distances (`_checked`)."""
    n = q.shape[0]
    for j in range(n):
        lo[j] = min(max(lower[j] - q[j], -max_step), 0.0)
        hi[j] = max(min(upper[j] - q[j], max_step), 0.0)
        dq[j] = min(max(dq_task[j], lo[j]), hi[j])
        bl[j] = lo[j]
        bu[j] = hi[j]
    starts, tips = pose(parents, lengths, base, q)
    room = rows.shape[0]
    count = 0
    violated = False
    long_arm = n > SELF_ROWS_ALL  # then self pairs beyond aim + self_band get no row
    for k in range(pair_link.shape[0]):
        if long_arm and pair_other[k] >= 0:
            bound = self_gap_bound(k, starts, tips, radii, pair_link, pair_other)
            if bound >= aim + self_band:
                dist[k] = bound
                continue
        gap, px, py, nx, ny = pair_gap(k, starts, tips, radii, kinds, shapes, pair_link,
                                       pair_other, pair_obstacle, pair_end)
        dist[k] = gap
        if long_arm and pair_other[k] >= 0 and gap >= aim + self_band:
            continue
        row = rows[count] if count < room else g  # written in place: kept if it can bind
        pair_gradient(k, gap, px, py, nx, ny, parents, starts, radii, pair_link, pair_other,
                      row)
        b = -gain * (gap - aim)
        lowest = 0.0
        along = 0.0
        for c in range(n):
            lowest += min(row[c] * lo[c], row[c] * hi[c])
            along += row[c] * dq[c]
        if lowest < b:  # the box lets g·Δq fall below b: the row can bind
            if count < room:
                bl[n + count] = b
                bu[n + count] = _INF
            count += 1
            if along < b:
                violated = True
    if count > room:
        return -count, False
    qp = violated or qp_anyway
    if not qp:  # (qp, not a literal False: one specialisation of _checked for both callers)
        _checked(parents, lengths, base, radii, q, dq, lo, hi, qp, kinds, shapes, pair_link,
                 pair_other, pair_obstacle, pair_end, dist, margin)
    return count, qp


@njit
def _hold_drifts(parents, lengths, base, q, links, goals, out):
    """How far each held tip (links[k]) is from its goal at q (into out)."""
    starts, tips = pose(parents, lengths, base, q)
    for k in range(links.shape[0]):
        out[k] = np.sqrt((tips[links[k], 0] - goals[k, 0]) ** 2
                         + (tips[links[k], 1] - goals[k, 1]) ** 2)


class ConstraintFilter:
    """The step filter of mode `constraint`; cheap to build (the scene arrays are cached), and
    it keeps its buffers: a call allocates only what DAQP returns and the Hessian."""

    def __init__(self, geo: Geometry, settings: SolverSettings,
                 holds: Sequence[int] = (), hold_drift: float = 5e-4) -> None:
        self.geo = geo
        self.arm = geo.arm
        self.margin = settings.margin
        self.aim = settings.margin + max(BUFFER, 0.1 * settings.margin)
        self.gain = settings.damper_gain
        self.damping = max(settings.damping, 1e-3)
        self.holds = tuple(holds)  # target indices that are locked tips
        self.hold_drift = hold_drift
        self.qp_solves = 0
        arm = geo.arm
        n = arm.n
        self._arm_args = (arm.parents, arm.lengths, arm.base_xy, arm.radii)
        self._pair_args = (geo.kinds, geo.shapes, geo.pair_link, geo.pair_other,
                           geo.pair_obstacle, geo.pair_end)
        self._dist = np.empty(geo.pairs)
        self._self_band = 2.0 * float(np.max(arm.lengths))
        self._lo, self._hi, self._dq, self._g = (np.empty(n) for _ in range(4))
        self._damping_i: np.ndarray | None = None  # λ²I, made at the first QP (n² floats)
        self._grow(min(geo.pairs, 64))

    def _grow(self, rows: int) -> None:
        """Room for `rows` damper rows (and DAQP's bounds and senses for them)."""
        n = self.arm.n
        self._rows = np.empty((rows, n))
        self._bl, self._bu = np.empty(n + rows), np.empty(n + rows)
        self._sense = np.zeros(n + rows, dtype=np.intc)

    def clearance(self, q: np.ndarray) -> float:
        """The pose's clearance (`ik.loop._descending` checks a shortened step with it)."""
        return clearance_at(self.geo, q)

    def __call__(self, ctx: StepContext) -> np.ndarray:
        return self.filter_arrays(ctx.q, ctx.jacobian, ctx.error, ctx.dq_task, ctx.targets,
                                  ctx.settings.max_step)

    def filter_arrays(self, q: np.ndarray, jacobian: np.ndarray, error: np.ndarray,
                      dq_task: np.ndarray, targets: tuple[Target, ...],
                      max_step: float) -> np.ndarray:
        """The filter on the step context's arrays (`StepContext`'s fields without the copies:
        `ik.loop` passes its engine's scratch, which this only reads): a new array, the step."""
        arm = self.arm
        hold_rows = self._hold_rows(jacobian, error, targets)
        while True:
            count, qp = _dampers(*self._arm_args, arm.lower, arm.upper, q, dq_task, max_step,
                                 *self._pair_args, self.aim, self.gain, self._self_band,
                                 self.margin, hold_rows is not None, self._lo, self._hi,
                                 self._dq, self._dist, self._rows, self._bl, self._bu, self._g)
            if count >= 0:
                break
            self._grow(min(2 * -count, self.geo.pairs))
        if not qp:
            return self._dq.copy()
        dq = self._solve_qp(q, jacobian, error, dq_task, count, hold_rows)
        return self._held(targets, q, dq) if self.holds else dq

    def _hold_rows(self, jacobian: np.ndarray, error: np.ndarray,
                   targets: tuple[Target, ...]) -> tuple[np.ndarray, np.ndarray] | None:
        """Locked tips as equality rows J_h Δq = e_h: to first order they do not drift at all."""
        if not self.holds:
            return None
        rows, err = [], []
        r = 0
        for k, t in enumerate(targets):
            if k in self.holds:
                rows.append(jacobian[r:r + 2])
                err.append(error[r:r + 2])
            r += t.rows
        return np.vstack(rows), np.concatenate(err)

    def _solve_qp(self, q: np.ndarray, jac: np.ndarray, error: np.ndarray,
                  dq_task: np.ndarray, k: int,
                  hold_rows: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
        """min ½‖JΔq − e‖² + ½λ²‖Δq‖² under the k damper rows and the box that `_dampers` left
        in the buffers (DAQP); when that is infeasible (a pair inside the margin that cannot
        open while the tips stay locked), first only forbid every pair from getting worse,
        then drop the locks. The result is clipped to the box and checked against the true
        distances (`_checked`), a new array."""
        n = self.arm.n
        if self._damping_i is None:
            self._damping_i = self.damping ** 2 * np.eye(n)
        hess = jac.T @ jac
        hess += self._damping_i
        lin = -(jac.T @ error)
        self.qp_solves += 1
        grad, bl, bu, sense = self._rows[:k], self._bl[:n + k], self._bu[:n + k], \
            self._sense[:n + k]
        attempts = [(False, hold_rows), (True, hold_rows)]
        if hold_rows is not None:
            attempts.append((True, None))
        for relax, holds in attempts:
            a, lower, upper, kinds = grad, bl, bu, sense
            if relax:
                lower = bl.copy()
                lower[n:] = np.minimum(bl[n:], 0.0)
            if holds is not None:
                a = np.vstack([grad, holds[0]])
                upper = np.concatenate([bu, holds[1]])
                lower = np.concatenate([lower, holds[1]])
                kinds = np.concatenate([sense, np.full(len(holds[1]), _EQUALITY, np.intc)])
            if a.shape[0] == 0:
                x = np.array(dq_task, dtype=float)
            else:
                x, _, flag, _ = daqp.solve(hess, lin, a, upper, lower, kinds)
                if flag < 1:
                    continue
            if _checked(*self._arm_args, q, x, self._lo, self._hi, True, *self._pair_args,
                        self._dist, self.margin):
                return x
        return np.zeros(n)

    def _held(self, targets: tuple[Target, ...], q: np.ndarray,
              dq: np.ndarray) -> np.ndarray:
        """The checked step halved until no locked tip drifts past `hold_drift` (or more than
        it already has)."""
        if not dq.any():
            return dq
        held = [targets[k] for k in self.holds]
        links = np.array([t.link for t in held], dtype=np.int64)
        goals = np.array([t.position for t in held], dtype=float).reshape(len(held), 2)
        now, nxt = np.empty(len(held)), np.empty(len(held))
        _hold_drifts(*self._arm_args[:3], q, links, goals, now)
        allowed = np.maximum(self.hold_drift, now) + _SLACK
        while dq.any():
            _hold_drifts(*self._arm_args[:3], q + dq, links, goals, nxt)
            if np.all(nxt <= allowed):
                break
            dq = dq * 0.5 if np.max(np.abs(dq)) > 1e-9 else np.zeros_like(dq)
        return dq
