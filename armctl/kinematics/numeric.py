"""The compiled primitives every kinematics kernel is built from, and the only compiled FK.

FK of every link, Jacobian rows of a point or an absolute angle, the Cholesky solve of a small
symmetric positive definite system, the angle wrap, and the capsule distances of clearance. The
IK iteration (`ik.step`), the batch (`ik.batch_kernel`), clearance and the constraint filter all
call these; nothing else in the package re-derives them.

Links are a tree stored parents first (`model.Arm`); "joint j moves link i" is found by walking
i's parent chain (`parents[i]`, -1 at the base), so a Jacobian row costs O(depth), never an n×n
ancestor matrix. numba compiles each function once per argument types and caches it on disk
(`armctl.kinematics.jit` picks the cache directory).
"""

from __future__ import annotations

import math

import numpy as np

from armctl.kinematics.jit import njit

TWO_PI = 2.0 * math.pi
# Functions that allocate nothing are compiled without numba's reference counting: an array
# argument of a function with loops or several exits otherwise costs an atomic incref/decref
# pair per call, which in the IK iteration (`ik.step`) was most of its time (0.6 of 0.85 µs an
# iteration on a 3-link arm, measured). Their callers keep the arrays alive for the call.
NO_REFCOUNT = {"_nrt": False}


def into_the_iteration(expr, caller, callee) -> bool:
    """numba's inline cost model (njit(inline=...)): inline into the IK iteration's `propose`
    only, where a call with its half-dozen array arguments costs ~30 % of an iteration on a
    3-link arm, and call it everywhere else, where inlining would only add compile time."""
    return caller.func_id.func_name == "propose"


@njit
def wrap(a: float) -> float:
    """An angle difference brought into [-π, π), so an orientation error turns the short way."""
    return (a + math.pi) % TWO_PI - math.pi


@njit(inline=into_the_iteration, **NO_REFCOUNT)
def forward(parents, lengths, bx, by, q, starts, tips, angles):
    """One pass, parents first: θ_i = θ_parent + q_i, start_i = tip_parent (the base for a
    root), tip_i = start_i + L_i·(cos θ_i, sin θ_i)."""
    for i in range(q.shape[0]):
        p = parents[i]
        if p < 0:
            a = q[i]
            sx = bx
            sy = by
        else:
            a = angles[p] + q[i]
            sx = tips[p, 0]
            sy = tips[p, 1]
        angles[i] = a
        starts[i, 0] = sx
        starts[i, 1] = sy
        tips[i, 0] = sx + lengths[i] * math.cos(a)
        tips[i, 1] = sy + lengths[i] * math.sin(a)


@njit
def pose(parents, lengths, base, q):
    """`forward` into new arrays: (starts, tips) for a base given as an array [x, y]."""
    n = q.shape[0]
    starts = np.empty((n, 2))
    tips = np.empty((n, 2))
    angles = np.empty(n)
    forward(parents, lengths, base[0], base[1], q, starts, tips, angles)
    return starts, tips


@njit(inline=into_the_iteration, **NO_REFCOUNT)
def point_rows(parents, starts, link, px, py, jac, r):
    """Rows r, r+1 of jac: ∂p/∂θ_j = ẑ × (p − p_j) for a point p on `link` and every joint j
    on its chain (Buss 2004, eq. 2, planar case), zero for the other joints."""
    for j in range(jac.shape[1]):
        jac[r, j] = 0.0
        jac[r + 1, j] = 0.0
    j = link
    while j >= 0:
        jac[r, j] = -(py - starts[j, 1])
        jac[r + 1, j] = px - starts[j, 0]
        j = parents[j]


@njit(inline=into_the_iteration, **NO_REFCOUNT)
def angle_row(parents, link, jac, r):
    """Row r of jac: ∂θ_link/∂q_j, 1 for every joint on the link's chain, else 0."""
    for j in range(jac.shape[1]):
        jac[r, j] = 0.0
    j = link
    while j >= 0:
        jac[r, j] = 1.0
        j = parents[j]


@njit(**NO_REFCOUNT)
def chain_length(parents, lengths, link, scratch):
    """The link's chain fully stretched: its own and its ancestors' lengths summed root first,
    in the order (so to the last bit) of `model.Arm.link_reach`; scratch (n floats) holds the
    chain's lengths meanwhile, so nothing is allocated."""
    depth = 0
    j = link
    while j >= 0:
        scratch[depth] = lengths[j]
        depth += 1
        j = parents[j]
    total = 0.0
    for d in range(depth - 1, -1, -1):
        total += scratch[d]
    return total


@njit(**NO_REFCOUNT)
def root_of(parents, link):
    while parents[link] >= 0:
        link = parents[link]
    return link


@njit(**NO_REFCOUNT)
def cholesky_solve(a, b, m):
    """Solve a x = b in place (x in b) for the leading m×m block of a symmetric positive
    definite a (JJᵀ + λ²I), by Cholesky; a's lower triangle is overwritten. numba's np.linalg
    needs SciPy's LAPACK, which armctl does not depend on, and m is 2 or 3 per target here."""
    for i in range(m):
        for j in range(i + 1):
            s = a[i, j]
            for p in range(j):
                s -= a[i, p] * a[j, p]
            if i == j:
                a[i, i] = math.sqrt(max(s, 1e-300))
            else:
                a[i, j] = s / a[j, j]
    for i in range(m):  # L y = b
        s = b[i]
        for p in range(i):
            s -= a[i, p] * b[p]
        b[i] = s / a[i, i]
    for i in range(m - 1, -1, -1):  # Lᵀ x = y
        s = b[i]
        for p in range(i + 1, m):
            s -= a[p, i] * b[p]
        b[i] = s / a[i, i]


# ---------------------------------------------------------------------------------------------
# capsules (clearance): a link is the segment start -> tip swept by a disc of its radius


@njit(**NO_REFCOUNT)
def closest_on_segment(ax, ay, bx, by, px, py):
    """The point of segment a-b closest to p."""
    dx = bx - ax
    dy = by - ay
    ll = dx * dx + dy * dy
    t = 0.0
    if ll > 0.0:
        t = min(1.0, max(0.0, ((px - ax) * dx + (py - ay) * dy) / ll))
    return ax + t * dx, ay + t * dy


@njit(**NO_REFCOUNT)
def segment_segment(a0x, a0y, a1x, a1y, b0x, b0y, b1x, b1y):
    """Closest points (on a, on b) of two segments in the plane and their distance: 0 where
    they cross, else the minimum is at an endpoint of one of them."""
    rx = a1x - a0x
    ry = a1y - a0y
    sx = b1x - b0x
    sy = b1y - b0y
    den = rx * sy - ry * sx
    if den != 0.0:
        t = ((b0x - a0x) * sy - (b0y - a0y) * sx) / den
        u = ((b0x - a0x) * ry - (b0y - a0y) * rx) / den
        if 0.0 <= t <= 1.0 and 0.0 <= u <= 1.0:
            px = a0x + t * rx
            py = a0y + t * ry
            return px, py, px, py, 0.0
    best = np.inf
    pax = pay = pbx = pby = 0.0
    for end in range(4):  # the ends of a against segment b, then the ends of b against a
        on_a = end >= 2
        if on_a:
            ex, ey = (b0x, b0y) if end == 2 else (b1x, b1y)
            cx, cy = closest_on_segment(a0x, a0y, a1x, a1y, ex, ey)
        else:
            ex, ey = (a0x, a0y) if end == 0 else (a1x, a1y)
            cx, cy = closest_on_segment(b0x, b0y, b1x, b1y, ex, ey)
        d = (ex - cx) ** 2 + (ey - cy) ** 2
        if d < best:
            best = d
            if on_a:
                pax, pay, pbx, pby = cx, cy, ex, ey
            else:
                pax, pay, pbx, pby = ex, ey, cx, cy
    return pax, pay, pbx, pby, math.sqrt(best)


CIRCLE, HALF_PLANE, SEGMENT = 0, 1, 2


@njit(**NO_REFCOUNT)
def pair_gap(k, starts, tips, radii, kinds, shapes, pair_link, pair_other, pair_obstacle,
             pair_end):
    """Pair k of a packed scene (`clearance.Geometry`): (gap, closest point on the link, unit
    normal pointing away from the other shape); the gap is negative when the shapes overlap."""
    i = pair_link[k]
    a0x = starts[i, 0]
    a0y = starts[i, 1]
    a1x = tips[i, 0]
    a1y = tips[i, 1]
    j = pair_other[k]
    if j >= 0:
        pax, pay, pbx, pby, d = segment_segment(a0x, a0y, a1x, a1y, starts[j, 0], starts[j, 1],
                                                tips[j, 0], tips[j, 1])
        gap = d - radii[i] - radii[j]
    else:
        o = pair_obstacle[k]
        kind = kinds[o]
        if kind == CIRCLE:
            cx = shapes[o, 0]
            cy = shapes[o, 1]
            pax, pay = closest_on_segment(a0x, a0y, a1x, a1y, cx, cy)
            pbx = cx
            pby = cy
            d = math.sqrt((pax - cx) ** 2 + (pay - cy) ** 2)
            gap = d - shapes[o, 2] - radii[i]
        elif kind == HALF_PLANE:
            nx = shapes[o, 2]
            ny = shapes[o, 3]
            pax = a0x if pair_end[k] == 0 else a1x
            pay = a0y if pair_end[k] == 0 else a1y
            h = (pax - shapes[o, 0]) * nx + (pay - shapes[o, 1]) * ny
            return h - radii[i], pax, pay, nx, ny
        else:
            pax, pay, pbx, pby, d = segment_segment(a0x, a0y, a1x, a1y, shapes[o, 0],
                                                    shapes[o, 1], shapes[o, 2], shapes[o, 3])
            gap = d - shapes[o, 4] - radii[i]
    if d > 1e-12:
        nx = (pax - pbx) / d
        ny = (pay - pby) / d
    else:  # touching centre lines: push off perpendicular to the link
        lx = a1x - a0x
        ly = a1y - a0y
        ll = math.sqrt(lx * lx + ly * ly)
        nx = -ly / ll
        ny = lx / ll
    return gap, pax, pay, nx, ny


@njit(**NO_REFCOUNT)
def gradient_row(row, parents, link, starts, px, py, nx, ny, sign):
    """Add sign · ∂d/∂q to row for a gap d whose closest point p on `link` moves along the
    normal n: ∂d/∂q_j = n · (ẑ × (p − p_j)) for every joint j on the link's chain
    (Maciejewski & Klein 1985, the obstacle Jacobian of the critical point)."""
    j = link
    while j >= 0:
        row[j] += sign * (-nx * (py - starts[j, 1]) + ny * (px - starts[j, 0]))
        j = parents[j]


@njit(**NO_REFCOUNT)
def pair_gradient(k, gap, px, py, nx, ny, parents, starts, radii, pair_link, pair_other, row):
    """row = ∂(gap of pair k)/∂q; for a self pair the other link's closest point p − d·n
    moves the gap the other way."""
    for c in range(row.shape[0]):
        row[c] = 0.0
    gradient_row(row, parents, pair_link[k], starts, px, py, nx, ny, 1.0)
    j = pair_other[k]
    if j >= 0:
        d = gap + radii[pair_link[k]] + radii[j]
        gradient_row(row, parents, j, starts, px - d * nx, py - d * ny, nx, ny, -1.0)


@njit(**NO_REFCOUNT)
def self_gap_bound(k, starts, tips, radii, pair_link, pair_other):
    """A lower bound on the gap of self pair k from the links' midpoints (every point of a link
    is within half its length of its midpoint): a few flops, where `pair_gap` is ~40."""
    i = pair_link[k]
    j = pair_other[k]
    dx = 0.5 * (starts[i, 0] + tips[i, 0] - starts[j, 0] - tips[j, 0])
    dy = 0.5 * (starts[i, 1] + tips[i, 1] - starts[j, 1] - tips[j, 1])
    hi = 0.5 * math.sqrt((tips[i, 0] - starts[i, 0]) ** 2 + (tips[i, 1] - starts[i, 1]) ** 2)
    hj = 0.5 * math.sqrt((tips[j, 0] - starts[j, 0]) ** 2 + (tips[j, 1] - starts[j, 1]) ** 2)
    return math.sqrt(dx * dx + dy * dy) - hi - hj - radii[i] - radii[j]


# ---------------------------------------------------------------------------------------------
# the SVD of a task Jacobian (pinv and sdls): m rows, m small, n up to thousands of columns

JACOBI_TOL = 1e-15  # rows count as orthogonal when |w_p·w_q| <= this · ‖w_p‖‖w_q‖ (~5 ε)
JACOBI_SWEEPS = 40  # one-sided Jacobi converges quadratically: m <= 6 rows settle in < 10


@njit
def row_svd(w, u, s):
    """The SVD A = U Σ Vᵀ of the m×n matrix held in w (m small), in place, by one-sided Jacobi
    (Hestenes 1958; Golub & Van Loan, Matrix Computations, 4th ed., sec. 8.6.4).

    Plane rotations of pairs of w's rows make them mutually orthogonal; on return
    A = u · w, row i of w is σ_i v_iᵀ (v_i the right singular vector), column i of u (m×m,
    orthogonal) the left one, s[i] = σ_i = ‖w_i‖, in descending order as numpy.linalg.svd
    gives them (m > n leaves m − n rows at rounding level). Why not the eigenvectors of AAᵀ
    (what `ik.step._sym_eig` does for the holds): forming AAᵀ squares the singular values, so
    a σ ratio of 1e-8 sits at the 1e-16 rounding of AAᵀ and is lost; here each rotation
    works on the rows themselves, so every σ is accurate to ~ε·σ_max (Demmel & Veselić 1992)
    and pinv's cutoff and sdls's per-σ clamps see the right values. Cost O(n·m²) a sweep,
    no n×n array; nothing allocated."""
    m, n = w.shape
    total = 0.0  # ‖A‖_F², which the rotations keep
    for i in range(m):
        for j in range(m):
            u[i, j] = 1.0 if i == j else 0.0
        for j in range(n):
            total += w[i, j] * w[i, j]
    # a row left at rounding level (the m − n rows of a tall matrix, a rank deficiency) is zero:
    # its direction is noise that no rotation would make orthogonal, sweep after sweep
    zero = JACOBI_TOL * JACOBI_TOL * total
    for _ in range(JACOBI_SWEEPS):
        rotated = False
        for p in range(m - 1):
            for q in range(p + 1, m):
                a = 0.0
                b = 0.0
                g = 0.0
                for j in range(n):
                    wp = w[p, j]
                    wq = w[q, j]
                    a += wp * wp
                    b += wq * wq
                    g += wp * wq
                if (a <= zero or b <= zero or g == 0.0
                        or abs(g) <= JACOBI_TOL * math.sqrt(a) * math.sqrt(b)):
                    continue
                rotated = True
                # the 2×2 symmetric Schur decomposition of [[a, g], [g, b]] (GVL sec. 8.5.2)
                zeta = (b - a) / (2.0 * g)
                t = 1.0 / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                if zeta < 0.0:
                    t = -t
                c = 1.0 / math.sqrt(1.0 + t * t)
                sn = c * t
                for j in range(n):
                    wp = w[p, j]
                    wq = w[q, j]
                    w[p, j] = c * wp - sn * wq
                    w[q, j] = sn * wp + c * wq
                for k in range(m):
                    up = u[k, p]
                    uq = u[k, q]
                    u[k, p] = c * up - sn * uq
                    u[k, q] = sn * up + c * uq
        if not rotated:
            break
    for i in range(m):
        a = 0.0
        for j in range(n):
            a += w[i, j] * w[i, j]
        s[i] = math.sqrt(a)
    for i in range(m - 1):  # selection sort, descending: rows of w with columns of u
        big = i
        for k in range(i + 1, m):
            if s[k] > s[big]:
                big = k
        if big != i:
            s[i], s[big] = s[big], s[i]
            for j in range(n):
                w[i, j], w[big, j] = w[big, j], w[i, j]
            for k in range(m):
                u[k, i], u[k, big] = u[k, big], u[k, i]
