"""The one compiled IK iteration (`propose`) and the loop that runs it to the end (`run`).

Every iteration, for every method (dls, transpose, pinv, sdls), serial chains and trees alike
(the algorithm of `ik.loop`, whose numpy version is the tests' oracle; Buss 2004, sec. 5; Buss &
Kim 2005, sec. 4):
1. the task error is clamped per target to D_max (orientation rows to γ_max);
2. the method proposes Δθ; joints at a limit that the step would push further out lose their
   column and the step is solved again; held tips (`Target.hold`) are the primary task and the
   method runs in their null space (task priority, Nakamura 1987; `_priority`);
3. the step is scaled uniformly to max_step and must not increase the free targets' Σe² (nor
   worsen the holds past tolerance): dls raises λ four-fold, the others halve the step, until
   it descends; an accepted dls step sets the next λ from the gain ratio (Levenberg–Marquardt).
A step filter (obstacle avoidance) runs between `propose` and the move, in `ik.loop.iterate`.

Everything works in one scratch array `ws` (of shape `work_size`) laid out by `views`, so a
solve allocates nothing per iteration. The arm is passed as its parents/lengths/limits arrays
(`arm_arrays`); a Jacobian row walks one parent chain (O(depth)), so an iteration costs
O(n · rows), and the scratch is O(n · rows) too: no n×n array, with or without holds.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from armctl.kinematics.ik import svd_methods
from armctl.kinematics.jit import njit
from armctl.kinematics.model import Arm
from armctl.kinematics.numeric import (
    NO_REFCOUNT,
    angle_row,
    cholesky_solve,
    forward,
    point_rows,
    wrap,
)
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.targets import Target

MIN_DAMPING = 1e-6  # the floor λ adapts down to (m); below it JJᵀ + λ²I is numerically singular
MAX_TRIES = 12  # step retries per iteration before the arm counts as unable to descend
# eigenvalues of J_h J_hᵀ below this (times the largest) count as zero: σ ratio 1e-6, well above
# the ~1e-16 rounding of a Gram matrix (a held tip with one moving joint has rank 1, not 2)
HOLD_RANK = 1e-12
# entries of J_s N below this (times max |J_s|) are the projector's rounding, not motion: when
# the holds leave the secondary no freedom, J_s N must be exactly zero, or transpose's α would
# blow that noise up into a full step
NULL_NOISE = 1e-12

METHODS: dict[str, int] = {"dls": 0, "transpose": 1, "pinv": svd_methods.PINV,
                           "sdls": svd_methods.SDLS}
STATUS_NAMES: tuple[str, ...] = ("reached", "unreachable", "stalled")

# packed target columns (`pack_targets`)
T_LINK, T_X, T_Y, T_HAS_ORI, T_ORI, T_HELD = range(6)
T_COLS = 6
# parameters (`pack_params`)
(P_METHOD, P_DAMPING, P_TOL, P_MAXIT, P_MAXSTEP, P_MAXERR, P_GAMMA, P_ALPHA, P_REST, P_BASEX,
 P_BASEY, P_GROW) = range(12)
N_PARAMS = 12
# dls's trust radius grows by GROW after a clamped step the model predicted well (measured
# against Nocedal & Wright's 2 on `armctl bench ik`'s targets: 1 fewer iteration at 6 links)
GROW = 4.0
# the iteration's state (`begin`): λ, the free targets' Σe², the worst error, the holds' Σe²,
# the trust radius the position errors are clamped to
S_LAM, S_COST, S_WORST, S_COST_H, S_RADIUS = range(5)
N_STATE = 5


class ArmArrays(NamedTuple):
    """The arm as the kernels read it: parents (int64, -1 at the base), lengths, limits."""

    parents: np.ndarray
    lengths: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


def arm_arrays(arm: Arm) -> ArmArrays:
    """The arm's arrays (the arm's own, derived once by `model.Arm`)."""
    return ArmArrays(arm.parents, arm.lengths, arm.lower, arm.upper)


def pack_params(base: tuple[float, float], settings: SolverSettings,
                grow: bool = True) -> np.ndarray:
    """The settings as the kernels read them. `grow=False` keeps dls's trust radius at D_max:
    for a loop whose steps a filter changes (obstacle avoidance: the velocity dampers and the
    null-space motion are first-order, trusted only for short steps)."""
    p = np.empty(N_PARAMS)
    p[P_METHOD] = METHODS[settings.method]
    p[P_DAMPING] = settings.damping
    p[P_TOL] = settings.tolerance
    p[P_MAXIT] = settings.max_iterations
    p[P_MAXSTEP] = settings.max_step
    p[P_MAXERR] = settings.max_error
    p[P_GAMMA] = settings.gamma_max
    p[P_ALPHA] = math.nan if settings.alpha is None else settings.alpha
    if settings.method == "sdls":  # the method's one constant reaches `_method` as its alpha
        p[P_ALPHA] = settings.gamma_max
    p[P_REST] = settings.rest_step
    p[P_BASEX], p[P_BASEY] = base
    p[P_GROW] = GROW if grow else 1.0
    if settings.method in ("pinv", "sdls"):  # their kernels alone compile the SVD (svd_methods)
        p.flags.writeable = False
    return p


@lru_cache(maxsize=256)
def params(base: tuple[float, float], settings: SolverSettings, grow: bool = True) -> np.ndarray:
    """`pack_params`, built once per (base, settings); shared, so never written (the kernels
    only read it; a read-only flag would make numba compile a second specialisation: pinv's
    and sdls's are read-only for that, `svd_methods.method_code`)."""
    return pack_params(base, settings, grow)


def pack_targets(targets: tuple[Target, ...] | list[Target]) -> np.ndarray:
    """(k, 6): link, x, y, has orientation, orientation, held; holds must be resolved already."""
    out = np.zeros((len(targets), T_COLS))
    for k, t in enumerate(targets):
        assert t.position is not None, "resolve holds before packing targets"
        out[k, T_LINK] = t.link
        out[k, T_X], out[k, T_Y] = t.position
        if t.orientation is not None:
            out[k, T_HAS_ORI] = 1.0
            out[k, T_ORI] = t.orientation
        out[k, T_HELD] = 1.0 if t.held else 0.0
    return out


def supports(settings: SolverSettings) -> bool:
    """Whether the compiled step has the method (it has all four of `settings.METHODS`)."""
    return settings.method in METHODS


@njit(inline="always")
def task_rows(tgt):
    m = 0
    for k in range(tgt.shape[0]):
        m += 3 if tgt[k, T_HAS_ORI] != 0.0 else 2
    return m


def work_size(n: int, m: int) -> tuple[int, int]:
    """The shape of the scratch for n joints and m task rows (`views` lays it out): 11m + 27
    rows of max(n, m, N_STATE) floats, O(n·m)."""
    return 11 * m + 27, max(n, m, N_STATE)


work_size_jit = njit(work_size)


# rows of the scratch (`views`): starts and tips are 2×n blocks, the rest one row each, then
# the Jacobian (m rows), JJᵀ + λ²I (m rows), `_priority`'s 8m + 5 rows and the SVD's m + 3
# (`svd_methods`: its working copy of J and the singular values). R_STATE holds `run`'s
# state, R_SEED, R_RETRY, R_KEEP the swung retry's start, iterate and first path row
# (`kernel._solve_one`) and R_Q0 the start of `kernel._solve_tip`, so that none allocates.
(R_STARTS, R_TIPS, R_ANGLES, R_DQ, R_QTRY, R_FREE, R_TAKEN, R_E, R_EC, R_E0, R_Y,
 R_ORDER, R_STATE, R_SEED, R_RETRY, R_KEEP, R_Q0) = (0, 2, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14,
                                                     15, 16, 17, 18)
R_JAC = 19


@njit(inline="always")  # with the small helpers below: numba inlines them into propose/run
def views(ws, n, m):
    """The scratch's parts, as row blocks of the 2-D ws (an (n, 2) part is a transposed 2×n
    block): no reshape, whose error path would cost numba seconds to compile."""
    starts = ws[R_STARTS:R_STARTS + 2, :n].T
    tips = ws[R_TIPS:R_TIPS + 2, :n].T
    angles = ws[R_ANGLES, :n]
    dq = ws[R_DQ, :n]  # the method's step
    q_try = ws[R_QTRY, :n]
    free = ws[R_FREE, :n]  # 1.0 free, 0.0 a joint at a limit the step pushes outward
    taken = ws[R_TAKEN, :n]  # the proposal: q_try − q, 0 when no step descends
    e = ws[R_E, :m]  # the task error at the pose in starts/tips/angles
    ec = ws[R_EC, :m]  # the clamped error the method aims at
    e0 = ws[R_E0, :m]  # the error at q, kept while trial poses overwrite e
    y = ws[R_Y, :m]
    order = ws[R_ORDER, :m]  # task rows, the held targets' first
    jac = ws[R_JAC:R_JAC + m, :n]
    a = ws[R_JAC + m:R_JAC + 2 * m, :m]
    pw = ws[R_JAC + 2 * m:R_JAC + 10 * m + 5, :]  # `_priority`'s scratch: 8m + 5 rows
    sw = ws[R_JAC + 10 * m + 5:, :]  # pinv's and sdls's: m + 3 rows
    return starts, tips, angles, jac, e, ec, e0, a, y, dq, q_try, free, taken, order, pw, sw


@njit(inline="always")
def _error(tgt, tips, angles, e):
    """Fill the stacked error e = goal − current; return (Σe² of the free targets, the worst
    target's error, Σe² of the held ones, the worst held error)."""
    r = 0
    cost = 0.0
    worst = 0.0
    cost_h = 0.0
    worst_h = 0.0
    for k in range(tgt.shape[0]):
        link = int(tgt[k, T_LINK])
        ex = tgt[k, T_X] - tips[link, 0]
        ey = tgt[k, T_Y] - tips[link, 1]
        e[r] = ex
        e[r + 1] = ey
        c = ex * ex + ey * ey
        err = math.sqrt(ex * ex + ey * ey)
        r += 2
        if tgt[k, T_HAS_ORI] != 0.0:
            ea = wrap(tgt[k, T_ORI] - angles[link])
            e[r] = ea
            c += ea * ea
            err = max(err, abs(ea))
            r += 1
        if tgt[k, T_HELD] != 0.0:
            cost_h += c
            worst_h = max(worst_h, err)
        else:
            cost += c
        worst = max(worst, err)
    return cost, worst, cost_h, worst_h


@njit(inline="always")
def _jacobian(parents, tgt, starts, tips, jac):
    r = 0
    for k in range(tgt.shape[0]):
        link = int(tgt[k, T_LINK])
        point_rows(parents, starts, link, tips[link, 0], tips[link, 1], jac, r)
        r += 2
        if tgt[k, T_HAS_ORI] != 0.0:
            angle_row(parents, link, jac, r)
            r += 1


@njit(inline="always")
def _clamp(tgt, e, ec, max_error, max_angle):
    """Buss & Kim 2005, eq. (22) ClampMag per target: position error to `max_error` (the
    trust radius, D_max at the start), angle to γ. Returns whether a position error was cut
    (the radius may then grow)."""
    r = 0
    cut = False
    for k in range(tgt.shape[0]):
        ex = e[r]
        ey = e[r + 1]
        norm = math.sqrt(ex * ex + ey * ey)
        if norm > max_error:
            ex *= max_error / norm
            ey *= max_error / norm
            cut = True
        ec[r] = ex
        ec[r + 1] = ey
        r += 2
        if tgt[k, T_HAS_ORI] != 0.0:
            ec[r] = min(max(e[r], -max_angle), max_angle)
            r += 1
    return cut


@njit(inline="always")
def _jt_times(jac, free, v, out):
    """out = Jᵀv over the free columns (0 for the others)."""
    m, n = jac.shape
    for j in range(n):
        s = 0.0
        if free[j] != 0.0:
            for r in range(m):
                s += jac[r, j] * v[r]
        out[j] = s


@njit
def _row_kinds(tgt, kinds):
    """kinds[r]: 0.0 a position row, 1.0 an orientation row, over the free (not held) targets'
    rows in order: sdls's row groups, which `_method` reads from its y (`begin` writes them)."""
    r = 0
    for k in range(tgt.shape[0]):
        if tgt[k, T_HELD] == 0.0:
            kinds[r] = 0.0
            kinds[r + 1] = 0.0
            r += 2
            if tgt[k, T_HAS_ORI] != 0.0:
                kinds[r] = 1.0
                r += 1


@njit(inline="always")
def _method(method, jac, free, e, lam, alpha, a, y, dq, sw):
    """dq = Jᵀ(JJᵀ+λ²I)⁻¹e (dls, Buss 2004 eq. 11) or α Jᵀe (transpose, eqs. 6–7, Buss's α
    when alpha is NaN), over the free columns; pinv and sdls (`svd_methods`, with alpha as
    sdls's γ_max, y as its row kinds and sw as the SVD's scratch)."""
    m, n = jac.shape
    if method >= 2:
        svd_methods.svd_step(method, jac, free, e, alpha, a, y, dq, sw)
        return
    if method == 0 and m == 2:  # one position target: the 2×2 system in closed form
        a11 = lam * lam
        a12 = 0.0
        a22 = lam * lam
        for j in range(n):
            if free[j] != 0.0:
                a11 += jac[0, j] * jac[0, j]
                a12 += jac[0, j] * jac[1, j]
                a22 += jac[1, j] * jac[1, j]
        det = a11 * a22 - a12 * a12
        y0 = (a22 * e[0] - a12 * e[1]) / det
        y1 = (a11 * e[1] - a12 * e[0]) / det
        for j in range(n):
            dq[j] = (jac[0, j] * y0 + jac[1, j] * y1) if free[j] != 0.0 else 0.0
        return
    if method == 0:
        for r in range(m):
            for c in range(r + 1):
                s = 0.0
                for j in range(n):
                    if free[j] != 0.0:
                        s += jac[r, j] * jac[c, j]
                a[r, c] = s
            a[r, r] += lam * lam
            y[r] = e[r]
        cholesky_solve(a, y, m)
        _jt_times(jac, free, y, dq)
        return
    _jt_times(jac, free, e, dq)
    step = alpha
    if math.isnan(step):
        num = 0.0
        den = 0.0
        for r in range(m):
            s = 0.0
            for j in range(n):
                if free[j] != 0.0:
                    s += jac[r, j] * dq[j]
            num += e[r] * s
            den += s * s
        step = num / den if den > 0.0 else 0.0
    for j in range(n):
        dq[j] *= step


@njit(**NO_REFCOUNT)
def _sym_eig(g, u, m):
    """Cyclic Jacobi rotations (Golub & Van Loan, sec. 8.5): the leading m×m block of the
    symmetric g ends diagonal (its eigenvalues), u holds the eigenvectors in its columns."""
    for i in range(m):
        for j in range(m):
            u[i, j] = 1.0 if i == j else 0.0
    for _ in range(60):
        off = 0.0
        diag = 0.0
        for i in range(m):
            diag += g[i, i] * g[i, i]
            for j in range(i + 1, m):
                off += g[i, j] * g[i, j]
        if off <= 1e-32 * diag:
            return
        for p in range(m):
            for q in range(p + 1, m):
                if g[p, q] == 0.0:
                    continue
                theta = (g[q, q] - g[p, p]) / (2.0 * g[p, q])
                t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(m):  # g ← g R
                    gp = g[k, p]
                    gq = g[k, q]
                    g[k, p] = c * gp - s * gq
                    g[k, q] = s * gp + c * gq
                for k in range(m):  # g ← Rᵀ g
                    gp = g[p, k]
                    gq = g[q, k]
                    g[p, k] = c * gp - s * gq
                    g[q, k] = s * gp + c * gq
                for k in range(m):  # u ← u R
                    up = u[k, p]
                    uq = u[k, q]
                    u[k, p] = c * up - s * uq
                    u[k, q] = s * up + c * uq


@njit(**NO_REFCOUNT)
def _priority(method, jac, free, ec, lam, alpha, a, y, dq, order, mh, pw, sw):
    """The task-priority step, held rows primary (`methods.priority_step` is the oracle):
    Δθ = J_h⁺e_h + N·M(J_s N, e_s − J_s J_h⁺e_h), N = I − J_h⁺J_h, J_h⁺ = J_hᵀ(J_h J_hᵀ)⁺,
    with N never formed: J_s N = J_s − (J_s J_h⁺) J_h and N v = v − J_h⁺(J_h v), O(m·n).
    `order` lists the held rows first (mh of them), then the others."""
    m, n = jac.shape
    ms = m - mh
    jh = pw[0:mh, :n]
    js = pw[mh:m, :n]
    jt = pw[m:m + ms, :n]
    pinv = pw[m + ms:2 * m, :n].T  # J_h⁺ (n×mh): O(n·m), not O(n²)
    g = pw[2 * m:2 * m + mh, :mh]
    u = pw[3 * m:3 * m + mh, :mh]
    mm = pw[4 * m:4 * m + mh, :mh]
    sp = pw[5 * m:5 * m + ms, :mh]  # J_s J_h⁺
    rs = pw[6 * m, :ms]
    inv = pw[6 * m + 1, :mh]
    hv = pw[6 * m + 2, :mh]
    dqh = pw[6 * m + 3, :n]
    dqs = pw[6 * m + 4, :n]
    for r in range(mh):
        row = int(order[r])
        for j in range(n):
            jh[r, j] = jac[row, j] if free[j] != 0.0 else 0.0
    for r in range(ms):
        row = int(order[mh + r])
        for j in range(n):
            js[r, j] = jac[row, j] if free[j] != 0.0 else 0.0
    for r in range(mh):
        for c in range(mh):
            s = 0.0
            for j in range(n):
                s += jh[r, j] * jh[c, j]
            g[r, c] = s
    _sym_eig(g, u, mh)
    top = 0.0
    for k in range(mh):
        top = max(top, g[k, k])
    for k in range(mh):
        inv[k] = 1.0 / g[k, k] if top > 0.0 and g[k, k] > HOLD_RANK * top else 0.0
    for r in range(mh):
        for i in range(mh):
            s = 0.0
            for k in range(mh):
                s += u[r, k] * inv[k] * u[i, k]
            mm[r, i] = s
    for j in range(n):
        for i in range(mh):
            s = 0.0
            for r in range(mh):
                s += jh[r, j] * mm[r, i]
            pinv[j, i] = s
    for j in range(n):
        s = 0.0
        for i in range(mh):
            s += pinv[j, i] * ec[int(order[i])]
        dqh[j] = s
    if ms == 0:
        for j in range(n):
            dq[j] = dqh[j]
        return
    big = 0.0
    for r in range(ms):
        for j in range(n):
            big = max(big, abs(js[r, j]))
    noise = NULL_NOISE * big
    for r in range(ms):
        s = ec[int(order[mh + r])]
        for j in range(n):
            s -= js[r, j] * dqh[j]
        rs[r] = s
        for i in range(mh):
            s = 0.0
            for j in range(n):
                s += js[r, j] * pinv[j, i]
            sp[r, i] = s
        for c in range(n):
            s = js[r, c]
            for i in range(mh):
                s -= sp[r, i] * jh[i, c]
            jt[r, c] = s if abs(s) > noise else 0.0
    _method(method, jt, free, rs, lam, alpha, a, y, dqs, sw)
    for i in range(mh):
        s = 0.0
        for j in range(n):
            s += jh[i, j] * dqs[j]
        hv[i] = s
    for j in range(n):
        s = dqs[j]
        for i in range(mh):
            s -= pinv[j, i] * hv[i]
        dq[j] = dqh[j] + s


@njit(**NO_REFCOUNT)
def begin(parents, lengths, lower, upper, tgt, prm, q0, q, st, ws):
    """Start a solve: q = q0 clipped to the limits, its pose and error in ws, the held rows
    ordered first; st gets λ and the costs. Returns the number of held rows."""
    n = q0.shape[0]
    m = task_rows(tgt)
    starts, tips, angles, jac, e, ec, e0, a, y, dq, q_try, free, taken, order, pw, sw = \
        views(ws, n, m)
    mh = 0
    held = 0
    for pass_held in (True, False):
        r = 0
        for k in range(tgt.shape[0]):
            rows = 3 if tgt[k, T_HAS_ORI] != 0.0 else 2
            if (tgt[k, T_HELD] != 0.0) == pass_held:
                for i in range(rows):
                    order[mh] = r + i
                    mh += 1
            r += rows
        if pass_held:
            held = mh
    _row_kinds(tgt, y)
    for j in range(n):
        q[j] = min(max(q0[j], lower[j]), upper[j])
    forward(parents, lengths, prm[P_BASEX], prm[P_BASEY], q, starts, tips, angles)
    cost, worst, cost_h, _ = _error(tgt, tips, angles, e)
    st[S_LAM] = max(prm[P_DAMPING], MIN_DAMPING)
    st[S_COST] = cost
    st[S_WORST] = worst
    st[S_COST_H] = cost_h
    st[S_RADIUS] = prm[P_MAXERR]
    return held


@njit(**NO_REFCOUNT)
def propose(parents, lengths, lower, upper, tgt, prm, q, st, ws, mh, floor):
    """One iteration's proposal from q, whose pose and error are in ws: the Jacobian and the
    clamped error at q (jac, ec), then the largest descending step of the method (steps 1–3 of
    the module docstring). On success ws holds the trial q_try, its pose and error, `taken` =
    q_try − q, and st the trial's costs; st[S_LAM] is the next λ. Returns whether a step
    descended (if not, `taken` is zero and the pose in ws is that of the last trial)."""
    n = q.shape[0]
    m = task_rows(tgt)
    starts, tips, angles, jac, e, ec, e0, a, y, dq, q_try, free, taken, order, pw, sw = \
        views(ws, n, m)
    method = svd_methods.method_code(prm, P_METHOD)
    tol = prm[P_TOL]
    max_step = prm[P_MAXSTEP] * (st[S_RADIUS] / prm[P_MAXERR])  # the radius scales both bounds
    alpha = prm[P_ALPHA]
    cost = st[S_COST]
    cost_h = st[S_COST_H]
    _jacobian(parents, tgt, starts, tips, jac)
    radius = st[S_RADIUS]
    cut = _clamp(tgt, e, ec, radius, prm[P_GAMMA])
    for r in range(m):
        e0[r] = e[r]
    at_bound = False
    for j in range(n):
        if q[j] <= lower[j] or q[j] >= upper[j]:
            at_bound = True
    lam_try = st[S_LAM]
    shrink = 1.0
    for _ in range(MAX_TRIES):
        for j in range(n):
            free[j] = 1.0
        for _ in range(n + 1):
            if mh == 0:
                _method(method, jac, free, ec, lam_try, alpha, a, y, dq, sw)
            else:
                _priority(method, jac, free, ec, lam_try, alpha, a, y, dq, order, mh, pw, sw)
            if not at_bound:
                break
            newly = False
            for j in range(n):
                if free[j] != 0.0 and ((q[j] <= lower[j] and dq[j] < 0.0)
                                       or (q[j] >= upper[j] and dq[j] > 0.0)):
                    free[j] = 0.0
                    newly = True
            if not newly:
                break
        big = 0.0
        for j in range(n):
            if free[j] == 0.0:
                dq[j] = 0.0
            dq[j] *= shrink
            big = max(big, abs(dq[j]))
        scale = max_step / big if big > max_step else 1.0
        for j in range(n):
            q_try[j] = min(max(q[j] + dq[j] * scale, lower[j]), upper[j])
        forward(parents, lengths, prm[P_BASEX], prm[P_BASEY], q_try, starts, tips, angles)
        c, w, c_h, w_h = _error(tgt, tips, angles, e)
        if c <= cost and (w_h <= tol or c_h <= cost_h):
            if method == 0:  # Levenberg–Marquardt gain ratio of the free targets' rows
                left = 0.0
                for i in range(mh, m):
                    r = int(order[i])
                    s = 0.0
                    for j in range(n):
                        s += jac[r, j] * (q_try[j] - q[j])
                    d = e0[r] - s
                    left += d * d
                predicted = cost - left
                rho = (cost - c) / predicted if predicted > 0.0 else 0.0
                if rho < 0.25:
                    st[S_LAM] = lam_try * 2.0
                    st[S_RADIUS] = max(radius * 0.5, prm[P_MAXERR])
                elif rho > 0.75:
                    st[S_LAM] = max(lam_try * 0.5, floor)
                    if cut and mh == 0:  # a hold's path stays close to its manifold
                        st[S_RADIUS] = radius * prm[P_GROW]
                else:
                    st[S_LAM] = max(lam_try, floor)
            for j in range(n):
                taken[j] = q_try[j] - q[j]
            st[S_COST] = c
            st[S_WORST] = w
            st[S_COST_H] = c_h
            return True
        if method == 0:
            lam_try = max(lam_try, MIN_DAMPING) * 4.0
        else:
            shrink *= 0.5
    if method == 0:
        st[S_LAM] = lam_try
    for j in range(n):
        taken[j] = 0.0
    return False


@njit(**NO_REFCOUNT)
def settle(parents, lengths, tgt, prm, q, st, ws):
    """The pose and error of ws (and st's costs) recomputed at q: after a rejected proposal,
    or after a step filter moved the arm elsewhere."""
    n = q.shape[0]
    m = task_rows(tgt)
    starts, tips, angles, jac, e, ec, e0, a, y, dq, q_try, free, taken, order, pw, sw = \
        views(ws, n, m)
    forward(parents, lengths, prm[P_BASEX], prm[P_BASEY], q, starts, tips, angles)
    cost, worst, cost_h, _ = _error(tgt, tips, angles, e)
    st[S_COST] = cost
    st[S_WORST] = worst
    st[S_COST_H] = cost_h


@njit(**NO_REFCOUNT)
def damping_floor(prm, worst):
    """The smallest λ at this error: the configured λ while the worst target is D_max or
    farther, shrinking in proportion as it nears (the last iterations converge like
    Gauss–Newton)."""
    return max(MIN_DAMPING, prm[P_DAMPING] * min(1.0, worst / prm[P_MAXERR]))


@njit(**NO_REFCOUNT)
def _record(path, row, q):
    """path[row] = q, element by element (a slice assignment's shape check costs numba a
    second of compiling its error message)."""
    for j in range(q.shape[0]):
        path[row, j] = q[j]


# `run`'s first path row, for kernels to pass as ROW[0] or ROW[1]: numba types a constant
# argument as a literal and would compile `run` once per value (~1.6 s more of a cold start)
ROW = np.array([0, 1], dtype=np.int64)


@njit(**NO_REFCOUNT)
def run(parents, lengths, lower, upper, tgt, prm, q0, path, row0, q, ws):
    """The loop, without a step filter: `propose` and move until reached, at rest or out of
    iterations. q (out) ends at the last iterate; path (if it has rows) gets every iterate
    from row `row0` on. Returns (status code, worst error, iterations). Its state (`begin`)
    is a row of ws: the loop allocates nothing."""
    n = q0.shape[0]
    st = ws[R_STATE, :N_STATE]
    mh = begin(parents, lengths, lower, upper, tgt, prm, q0, q, st, ws)
    q_try = views(ws, n, task_rows(tgt))[10]
    tol = prm[P_TOL]
    max_it = int(prm[P_MAXIT])
    rest = prm[P_REST]
    record = path.shape[0] > 0
    if record:
        _record(path, row0, q)
    status = 2
    k = 0
    while True:
        if st[S_WORST] <= tol:
            status = 0
            break
        if k >= max_it:
            break
        floor = damping_floor(prm, st[S_WORST])
        step = 0.0
        if propose(parents, lengths, lower, upper, tgt, prm, q, st, ws, mh, floor):
            for j in range(n):
                step = max(step, abs(q_try[j] - q[j]))
                q[j] = q_try[j]
        else:
            settle(parents, lengths, tgt, prm, q, st, ws)
        k += 1
        if record:
            _record(path, row0 + k, q)
        if step < rest:
            status = 0 if st[S_WORST] <= tol else 1
            break
    return status, st[S_WORST], k
