"""The four Jacobian IK steps of Buss 2004 and Buss & Kim 2005, in plain numpy.

Each takes the task Jacobian J (m×n; columns of joints that must not move already zeroed) and the
clamped task error e (m) and returns a joint step Δθ (n). They are the readable reference (the
tests' oracle); the compiled step `armctl.kinematics.ik.step` has all four (pinv and sdls in
`ik.svd_methods`) and is tested against these. `priority_step` runs any of them as the
secondary task below held tips.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from armctl.kinematics.ik.step import HOLD_RANK, NULL_NOISE
from armctl.kinematics.ik.svd_methods import SINGULAR as _SINGULAR
from armctl.kinematics.settings import SolverSettings


def transpose_step(jac: np.ndarray, e: np.ndarray, alpha: float | None = None) -> np.ndarray:
    """Δθ = α Jᵀe with Buss's α = ⟨e, JJᵀe⟩ / ⟨JJᵀe, JJᵀe⟩ (Buss 2004, eqs. 6–7): the step that
    would make the first-order change of the error closest to e."""
    jte = jac.T @ e
    if alpha is None:
        jjte = jac @ jte
        denom = float(jjte @ jjte)
        if denom <= 0.0:
            return np.zeros(jac.shape[1])
        alpha = float(e @ jjte) / denom
    return alpha * jte


def pinv_step(jac: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Δθ = J⁺e via the SVD, dropping near-zero singular values (Buss 2004, eqs. 8–9)."""
    u, s, vt = np.linalg.svd(jac, full_matrices=False)
    if s.size == 0 or s[0] <= 0.0:
        return np.zeros(jac.shape[1])
    keep = s > _SINGULAR * s[0]
    return vt[keep].T @ ((u[:, keep].T @ e) / s[keep])


def dls_step(jac: np.ndarray, e: np.ndarray, damping: float) -> np.ndarray:
    """Δθ = Jᵀ(JJᵀ + λ²I)⁻¹e (Buss 2004, eq. 11): least squares that trades accuracy for small
    steps near singularities."""
    m = jac.shape[0]
    y = np.linalg.solve(jac @ jac.T + damping * damping * np.eye(m), e)
    return jac.T @ y


def sdls_step(jac: np.ndarray, e: np.ndarray, groups: Sequence[slice],
              gamma_max: float) -> np.ndarray:
    """Selectively damped least squares (Buss & Kim 2005, sec. 3): each singular direction's joint
    change is clamped to γ_i = min(1, N_i/M_i)·γ_max, where N_i = Σ_l ‖u_{l,i}‖ and
    M_i = σ_i⁻¹ Σ_j |v_{j,i}| Σ_l ‖∂s_l/∂θ_j‖ (eqs. 15–19) over the end-effector row groups l;
    the sum is clamped again to γ_max."""
    u, s, vt = np.linalg.svd(jac, full_matrices=False)
    n = jac.shape[1]
    dq = np.zeros(n)
    if s.size == 0 or s[0] <= 0.0:
        return dq
    rho = np.zeros(n)  # Σ_l ‖∂s_l/∂θ_j‖
    for g in groups:
        rho += np.linalg.norm(jac[g], axis=0)
    for i in range(s.size):
        if s[i] <= _SINGULAR * s[0]:
            continue
        alpha = float(u[:, i] @ e)
        n_i = sum(float(np.linalg.norm(u[g, i])) for g in groups)
        m_i = float(np.abs(vt[i]) @ rho) / s[i]
        gamma = gamma_max * min(1.0, n_i / m_i) if m_i > 0.0 else gamma_max
        phi = (alpha / s[i]) * vt[i]
        dq += clamp_max_abs(phi, gamma)
    return clamp_max_abs(dq, gamma_max)


def clamp_max_abs(w: np.ndarray, d: float) -> np.ndarray:
    """Buss & Kim 2005, eq. (20): scale w so that its largest component is at most d."""
    big = float(np.max(np.abs(w))) if w.size else 0.0
    return w * (d / big) if big > d else w


def method_step(method: str, jac: np.ndarray, e: np.ndarray, settings: SolverSettings,
                damping: float, groups: Sequence[slice]) -> np.ndarray:
    """Dispatch by name (settings.method); `damping` is the current λ of dls."""
    if method == "dls":
        return dls_step(jac, e, damping)
    if method == "sdls":
        return sdls_step(jac, e, groups, settings.gamma_max)
    if method == "pinv":
        return pinv_step(jac, e)
    return transpose_step(jac, e, settings.alpha)


def hold_pinv(jac_h: np.ndarray) -> np.ndarray:
    """J_h⁺ = J_hᵀ (J_h J_hᵀ)⁺, the pseudo-inverse through the small symmetric Gram matrix and its
    eigen-decomposition (the compiled kernel does the same by Jacobi rotations, `step._sym_eig`)."""
    m, n = jac_h.shape
    if m == 0:
        return np.zeros((n, 0))
    w, u = np.linalg.eigh(jac_h @ jac_h.T)
    top = float(w[-1])
    if top <= 0.0:
        return np.zeros((n, m))
    keep = w > HOLD_RANK * top
    uk = u[:, keep]
    return jac_h.T @ ((uk / w[keep]) @ uk.T)


def priority_step(method: str, jac_h: np.ndarray, e_h: np.ndarray, jac_s: np.ndarray,
                  e_s: np.ndarray, settings: SolverSettings, damping: float,
                  groups_s: Sequence[slice]) -> np.ndarray:
    """Task priority (Nakamura 1987; Siciliano & Slotine 1991), held tips first:

        Δθ = J_h⁺e_h + N · M(J̃_s, e_s − J_s J_h⁺e_h),  N = I − J_h⁺J_h,  J̃_s = J_s N,

    with M the chosen method as the secondary solver (dls gives the damped variant of Chiaverini
    1997, Buss 2004 sec. 6). The secondary step lives in the null space of the holds, so to first
    order it cannot move a held tip; `groups_s` are the secondary's row groups (for sdls)."""
    pinv = hold_pinv(jac_h)
    dq_h = pinv @ e_h
    if jac_s.shape[0] == 0:
        return dq_h
    # N = I − J_h⁺J_h is never formed (n×n): J_s N = J_s − (J_s J_h⁺) J_h, N v = v − J_h⁺(J_h v)
    jac_t = jac_s - (jac_s @ pinv) @ jac_h
    jac_t[np.abs(jac_t) <= NULL_NOISE * float(np.max(np.abs(jac_s)))] = 0.0
    dq_s = method_step(method, jac_t, e_s - jac_s @ dq_h, settings, damping, groups_s)
    return dq_h + (dq_s - pinv @ (jac_h @ dq_s))
