"""The batch kernel: many tip targets on one serial chain, each solved from an analytic seed.

From a fixed start a 3-link dls solve needs ~11 iterations (Buss 2004, eq. 11, with the
Levenberg–Marquardt λ schedule of `ik.loop`). A seed per target removes most of them: the last
link points along the base→target direction (or keeps its current absolute angle), and the
links before it, grouped into two straight segments, put the wrist point there by the two-link
closed form (law of cosines, Craig sec. 4.4; the elbow branch of the start first), every angle
unwrapped next to the start and checked against the limits. When that pose is inside the
limits it is exact (error ~1e-16, 0 iterations); otherwise it is clamped. Either way the same
dls loop as single solves (`step.run`) then runs to tolerance or rest, so
status means what it means for `solve`. A row left farther from its target than the geometry
forces is solved again from the start as `solve_free` would (`kernel._solve_one`, with its swung
retry), and the better answer kept: seeding never makes a row worse than the unseeded solve.

`ik.batch.seed_reference` is the same seed written independently on `two_link`'s closed form,
and the tests check that the compiled batch and that numpy reference agree row for row.
"""

from __future__ import annotations

import math

import numpy as np

from armctl.kinematics.ik import step
from armctl.kinematics.ik.kernel import _solve_one
from armctl.kinematics.ik.step import ArmArrays, run
from armctl.kinematics.ik.threads import run_rows
from armctl.kinematics.jit import njit
from armctl.kinematics.numeric import forward

_TWO_PI = 2.0 * math.pi


@njit
def _near(angle, current, lower, upper):
    """`angle` + 2πk nearest `current` inside [lower, upper], or NaN (as two_link._near).

    The wrapped value (k = 0) is within π of `current`, so when it fits it is the nearest; only
    otherwise are the others tried. `angle` itself is that value when it is within π already."""
    if lower <= angle <= upper and -math.pi <= angle - current < math.pi:
        return angle
    x = angle - current + math.pi
    base = current + (x - _TWO_PI * math.floor(x / _TWO_PI)) - math.pi
    if lower <= base <= upper:
        return base
    best = math.nan
    for k in (-1, 1, -2, 2):
        a = base + _TWO_PI * k
        if lower <= a <= upper and (math.isnan(best) or abs(a - current) < abs(best - current)):
            best = a
    return best


def _split(n: int) -> tuple[int, int]:
    """(m, h): links [0, h) and [h, m) are the two straight segments of the closed form;
    link n−1 is the pointing last link when n >= 3 (m = n − 1), else m = n."""
    m = n - 1 if n >= 3 else n
    return m, (m + 1) // 2


_split_jit = njit(_split)


def seed_chain(lengths, lower, upper, bx, by, gx, gy, q0, q):
    """Fill q (n >= 2) with the analytic seed for the last tip at (gx, gy), from start q0.

    Candidates in order: the last link's absolute angle φ along the base→target direction;
    φ turned from it either way by the δ that puts the wrist at √(A² + B²) from the base (the
    two segments' elbow at a right angle, far from the fold the limits forbid); φ of the
    start's last link; for each the start's elbow sign first. The first whose
    wrist point lies in the two segments' annulus and whose angles all fit the limits is
    taken; if none, the first candidate, clamped. Returns True when the seed is exact."""
    n = lengths.shape[0]
    m, h = _split_jit(n)
    seg_a = 0.0
    for j in range(h):
        seg_a += lengths[j]
    seg_b = 0.0
    for j in range(h, m):
        seg_b += lengths[j]
    last = lengths[n - 1] if m < n else 0.0
    dx = gx - bx
    dy = gy - by
    current = 0.0
    for j in range(n):
        current += q0[j]
    pref = 1.0 if q0[h] >= 0.0 else -1.0
    n_phi = 4 if m < n else 1
    dist = math.sqrt(dx * dx + dy * dy)
    aim = math.atan2(dy, dx)
    ux = dx / dist if dist > 0.0 else 1.0  # the unit base→target direction
    uy = dy / dist if dist > 0.0 else 0.0
    cos_turn = 1.0
    if dist * last > 0.0:
        cos_turn = (dist * dist + last * last - seg_a * seg_a - seg_b * seg_b) / (2.0 * dist * last)
        cos_turn = min(1.0, max(-1.0, cos_turn))
    sin_turn = math.sqrt(1.0 - cos_turn * cos_turn)
    for pick in range(2 * n_phi + 1):
        fallback = pick == 2 * n_phi  # nothing fitted: the first candidate, clamped
        c = 0 if fallback else pick
        # φ and its direction (cφ, sφ), by rotation rather than trigonometry where possible
        if c // 2 == 0:
            phi = aim
            cphi = ux
            sphi = uy
        elif c // 2 == 1 or c // 2 == 2:
            side = 1.0 if c // 2 == 1 else -1.0
            phi = aim + side * math.acos(cos_turn)
            cphi = ux * cos_turn - uy * side * sin_turn
            sphi = uy * cos_turn + ux * side * sin_turn
        else:
            phi = current
            cphi = math.cos(phi)
            sphi = math.sin(phi)
        sign = pref if c % 2 == 0 else -pref
        wx = dx - last * cphi
        wy = dy - last * sphi
        d = math.sqrt(wx * wx + wy * wy)
        exact = abs(seg_a - seg_b) <= d <= seg_a + seg_b
        if d >= seg_a + seg_b:
            t1 = math.atan2(wy, wx)
            t2 = 0.0
        elif d <= abs(seg_a - seg_b):
            t1 = math.atan2(wy, wx) if seg_a >= seg_b else math.atan2(wy, wx) + math.pi
            t2 = math.pi
        else:
            c2 = min(1.0, max(-1.0, (d * d - seg_a * seg_a - seg_b * seg_b)
                              / (2.0 * seg_a * seg_b)))
            s2 = sign * math.sqrt(1.0 - c2 * c2)
            t2 = math.atan2(s2, c2)  # ±acos(c2), by atan2: glibc's acos is ~3x slower
            # t1 = atan2(w) − atan2(B sin t2, A + B cos t2), as one atan2 of the rotated w
            vx = seg_a + seg_b * c2
            vy = seg_b * s2
            t1 = math.atan2(wy * vx - wx * vy, wx * vx + wy * vy)
        fits = exact
        for j in range(n):
            if j == 0:
                raw = t1
            elif j == h:
                raw = t2
            elif j == n - 1 and m < n:
                raw = phi - t1 - t2
            else:
                raw = 0.0
            lo = lower[j]
            hi = upper[j]
            a = _near(raw, q0[j], lo, hi)
            if math.isnan(a):
                fits = False
                x = raw - q0[j] + math.pi
                a = min(max(q0[j] + (x - _TWO_PI * math.floor(x / _TWO_PI)) - math.pi, lo), hi)
            q[j] = a
        if fits or fallback:
            return fits
    return False


_seed_chain = njit(seed_chain)


@njit(nogil=True)
def _solve_rows(geo, tgt_xy, prm, q0, q_out, status, error, iterations, lo, hi):
    """Rows [lo, hi), each: seed, `step.run` from the seed, and the unseeded solve from q0[i]
    (`kernel._solve_one`) only when the seeded one is left farther away than the geometry
    forces. Scratch is allocated once per call; rows write only their own outputs. Runs
    without the GIL. (No fastmath: NaN marks "no angle fits" in `_near`, and limits may be
    infinite.)"""
    parents, lengths, lower, upper = geo
    n = lengths.shape[0]
    bx = prm[step.P_BASEX]
    by = prm[step.P_BASEY]
    tol = prm[step.P_TOL]
    reach = 0.0
    for j in range(n):
        reach += lengths[j]
    if hi > lo:
        no_rec = np.empty((0, n))
        ws = np.empty(step.work_size_jit(n, 2))
        seed = np.empty(n)
        start = np.empty(n)
        q_alt = np.empty(n)
        starts = np.empty((n, 2))
        tips = np.empty((n, 2))
        angles = np.empty(n)
        tgt = np.zeros((1, step.T_COLS))
        tgt[0, step.T_LINK] = n - 1
        for i in range(lo, hi):
            gx = tgt_xy[i, 0]
            gy = tgt_xy[i, 1]
            tgt[0, step.T_X] = gx
            tgt[0, step.T_Y] = gy
            for j in range(n):  # a copy, not a view: no reference count per row
                start[j] = q0[i, j]
            _seed_chain(lengths, lower, upper, bx, by, gx, gy, start, seed)
            # the seed's tip, as `run` computes it: within tolerance, the loop would stop at
            # its first test, so it is not entered
            forward(parents, lengths, bx, by, seed, starts, tips, angles)
            x = tips[n - 1, 0]
            y = tips[n - 1, 1]
            w = math.sqrt((gx - x) * (gx - x) + (gy - y) * (gy - y))
            if w <= tol:
                for j in range(n):
                    q_out[i, j] = seed[j]
                status[i] = 0
                error[i] = w
                iterations[i] = 0
                continue
            s, w, k = run(parents, lengths, lower, upper, tgt, prm, seed, no_rec, step.ROW[0],
                          q_out[i], ws)
            if s != 0 and w > max(0.0, math.hypot(gx - bx, gy - by) - reach) + tol:
                s2, w2, k2, _ = _solve_one(parents, lengths, lower, upper, tgt, prm, q0[i],
                                            no_rec, q_alt, ws)
                if w2 < w:
                    s = s2
                    w = w2
                    for j in range(n):
                        q_out[i, j] = q_alt[j]
                k += k2
            status[i] = s
            error[i] = w
            iterations[i] = k


def solve_many_seeded(geo: ArmArrays, xy: np.ndarray, prm: np.ndarray, q0: np.ndarray,
                      threads: int | None = None,
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(status codes, q, error, iterations) for the last tip at each row of xy, from q0 (N×n),
    on `threads` threads (`threads.run_rows`)."""
    count, n = q0.shape
    q_out = np.empty((count, n))
    status = np.empty(count, dtype=np.int64)
    error = np.empty(count)
    iterations = np.empty(count, dtype=np.int64)
    run_rows(lambda lo, hi: _solve_rows(geo, xy, prm, q0, q_out, status, error, iterations,
                                        lo, hi), count, threads)
    return status, q_out, error, iterations
