"""The compiled pinv and sdls steps: the branch of `ik.step._method` for methods 2 and 3.

Both start from the SVD J = Σ_i σ_i u_i v_iᵀ of the task Jacobian over the free columns
(`numeric.row_svd`, one-sided Jacobi: numba's np.linalg.svd would need SciPy's LAPACK) and
mean exactly what their numpy oracles in `ik.methods` mean:

- pinv (Buss 2004, eqs. 8–9): Δθ = Σ_i v_i (u_iᵀe)/σ_i over σ_i > SINGULAR·σ_max.
- sdls (Buss & Kim 2005, sec. 3, eqs. 15–22): each singular direction's joint change
  φ_i = (u_iᵀe/σ_i) v_i is clamped (max-norm) to γ_i = γ_max·min(1, N_i/M_i), with
  N_i = Σ_l ‖u_{l,i}‖ and M_i = σ_i⁻¹ Σ_j |v_{j,i}| ρ_j, ρ_j = Σ_l ‖∂s_l/∂θ_j‖, over the row
  groups l (a position target's two rows, an orientation's one: `kinds`); the sum is clamped
  to γ_max again.

The SVD's working copy of J (m×n) and its singular values live in the step's scratch (`sw`,
the last m + 3 rows of `step.views`): the step is compiled without reference counting
(`numeric.NO_REFCOUNT`) and allocates nothing.

Compiled only when used: numba compiles every function a kernel can reach, even behind a
runtime branch, and this module would add seconds to every cold first solve. So the choice is
made by type, at compile time: `step.pack_params` makes pinv's and sdls's parameter array
read-only, `method_code` reads the method as an int from a writable one and as a float from a
read-only one, and `svd_step` compiles to this module's code only for a float method code.
A dls or transpose kernel never contains it; the first pinv or sdls solve compiles (and caches)
its own specialisation of the step.
"""

from __future__ import annotations

import math

from numba import types
from numba.extending import overload

from armctl.kinematics.jit import njit
from armctl.kinematics.numeric import row_svd

SINGULAR = 1e-9  # singular values below this (times σ_max) count as zero (pinv and sdls)
PINV, SDLS = 2, 3  # their codes in `ik.step.METHODS` (dls and transpose are 0 and 1)


def method_code(prm, index):
    """prm[index], the step's method code: an int from a writable prm (dls, transpose), a
    float from the read-only one of pinv and sdls, so that numba specialises on it."""
    return int(prm[index]) if prm.flags.writeable else float(prm[index])


@overload(method_code)
def _method_code(prm, index):
    if prm.mutable:
        return lambda prm, index: int(prm[index])
    return lambda prm, index: float(prm[index])


def svd_step(method, jac, free, e, gamma, u, kinds, dq, sw):
    """`_svd_step` for a float method code (see `method_code`); an int code has no SVD
    compiled in, so pinv or sdls with a writable parameter array is an error, not a guess."""
    if isinstance(method, int):
        raise ValueError(_WRITABLE)
    _svd_step(int(method), jac, free, e, gamma, u, kinds, dq, sw)


_WRITABLE = "pinv and sdls need their read-only parameters from ik.step.pack_params"


@overload(svd_step)
def _svd_step_by_type(method, jac, free, e, gamma, u, kinds, dq, sw):
    if isinstance(method, types.Integer):
        def no_svd(method, jac, free, e, gamma, u, kinds, dq, sw):
            raise ValueError(_WRITABLE)
        return no_svd

    def with_svd(method, jac, free, e, gamma, u, kinds, dq, sw):
        _svd_step(int(method), jac, free, e, gamma, u, kinds, dq, sw)
    return with_svd


@njit
def _svd_step(method, jac, free, e, gamma, u, kinds, dq, sw):
    """dq = the pinv (method 2) or sdls (method 3) step for the error e, over the free columns
    of jac (free[j] == 0.0: column j counts as zero and dq[j] is 0).

    gamma is sdls's γ_max; kinds[r] is 0.0 for a position row (with the row after it) and 1.0
    for an orientation row (sdls's row groups); u (at least m×m) is scratch."""
    m, n = jac.shape
    for j in range(n):
        dq[j] = 0.0
    if m == 0 or n == 0:
        return
    w = sw[:m, :n]  # the working copy of J over the free columns
    sv = sw[m:m + 2, :m]  # σ_i, then sdls's Σ_j |w_ij| ρ_j
    s = sv[0]
    for r in range(m):
        for j in range(n):
            w[r, j] = jac[r, j] if free[j] != 0.0 else 0.0
    row_svd(w, u, s)
    if not s[0] > 0.0:
        return
    if method == PINV:
        _pinv(w, u, s, e, dq)
    else:
        _sdls(jac, free, w, u, s, sv[1], e, gamma, kinds, dq)


@njit
def _along(u, s, e, i, m):
    """u_iᵀe / σ_i, the step along v_i, or NaN for a σ_i that counts as zero."""
    if not s[i] > SINGULAR * s[0]:
        return math.nan
    a = 0.0
    for r in range(m):
        a += u[r, i] * e[r]
    return a / s[i]


@njit
def _pinv(w, u, s, e, dq):
    """Δθ = Σ_i v_i (u_iᵀe)/σ_i over the kept σ_i (v_i = w_i/σ_i)."""
    m, n = w.shape
    for i in range(m):
        c = _along(u, s, e, i, m)
        if math.isnan(c):
            continue
        inv = 1.0 / s[i]
        for j in range(n):
            dq[j] += (w[i, j] * inv) * c


@njit
def _group_sum(x, col, m, kinds):
    """Σ_l ‖x[l, col]‖ over the row groups l of the first m rows (a position's two rows, an
    orientation's one): ρ_j of a Jacobian column, N_i of a left singular vector."""
    total = 0.0
    r = 0
    while r < m:
        if kinds[r] == 0.0 and r + 1 < m:
            a = x[r, col]
            b = x[r + 1, col]
            total += math.sqrt(a * a + b * b)
            r += 2
        else:
            total += abs(x[r, col])
            r += 1
    return total


@njit
def _sdls(jac, free, w, u, s, mw, e, gamma, kinds, dq):
    """Buss & Kim's per-singular-vector clamps (see the module docstring), then the total's."""
    m, n = w.shape
    for i in range(m):
        mw[i] = 0.0
    for j in range(n):  # ρ_j on the fly: M_i σ_i² = Σ_j |w_ij| ρ_j needs no n-vector
        if free[j] == 0.0:
            continue
        rho = _group_sum(jac, j, m, kinds)
        for i in range(m):
            mw[i] += abs(w[i, j]) * rho
    for i in range(m):
        c = _along(u, s, e, i, m)
        if math.isnan(c):
            continue
        big_n = _group_sum(u, i, m, kinds)
        big_m = mw[i] / s[i] / s[i]
        gamma_i = gamma * min(1.0, big_n / big_m) if big_m > 0.0 else gamma
        inv = 1.0 / s[i]
        big = 0.0
        for j in range(n):
            big = max(big, abs((w[i, j] * inv) * c))
        scale = gamma_i / big if big > gamma_i else 1.0
        for j in range(n):
            dq[j] += ((w[i, j] * inv) * c) * scale
    big = 0.0
    for j in range(n):
        big = max(big, abs(dq[j]))
    if big > gamma:
        scale = gamma / big
        for j in range(n):
            dq[j] *= scale
