"""The compiled pinv and sdls: the one-sided Jacobi SVD against numpy's, each step against its
numpy oracle (`ik.methods`), a solve among obstacles, and the SVD kept out of dls's kernels.
(Iterate for iterate against the numpy loop: tests/kinematics/test_ik_kernel.py.)"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from armctl.cli import main
from armctl.kinematics.ik import step
from armctl.kinematics.ik.methods import pinv_step, sdls_step
from armctl.kinematics.ik.svd_methods import PINV, SDLS, _svd_step
from armctl.kinematics.model import Arm
from armctl.kinematics.numeric import row_svd
from armctl.kinematics.settings import SolverSettings
from armctl.kinematics.targets import Target


def jacobi_svd(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    w = np.array(a, dtype=float)
    u = np.empty((a.shape[0], a.shape[0]))
    s = np.empty(a.shape[0])
    row_svd(w, u, s)
    return u, s, w


def with_singular_values(rng: np.random.Generator, m: int, n: int,
                         sigma: np.ndarray) -> np.ndarray:
    q1, _ = np.linalg.qr(rng.normal(size=(m, m)))
    q2, _ = np.linalg.qr(rng.normal(size=(n, m)))
    return q1 @ np.diag(sigma) @ q2.T


def matrices() -> list[np.ndarray]:
    rng = np.random.default_rng(5)
    out = [rng.normal(size=(int(rng.integers(1, 7)), int(rng.integers(1, 40))))
           for _ in range(60)]  # m > n among them: rank n at most
    for _ in range(20):  # rank deficient: a product through fewer rows
        m, n = int(rng.integers(2, 7)), int(rng.integers(7, 40))
        rank = int(rng.integers(1, m))
        out.append(rng.normal(size=(m, rank)) @ rng.normal(size=(rank, n)))
    for ratio in (1e-4, 1e-6, 1e-8, 1e-10):  # near singular: σ_min / σ_max = ratio
        for m in (2, 3, 6):
            out.append(with_singular_values(rng, m, 30, np.geomspace(1.0, ratio, m)))
    out.append(with_singular_values(rng, 3, 2000, np.array([0.3, 0.2, 3e-9])))  # 2000 joints
    out.append(np.zeros((3, 5)))
    return out


def test_the_jacobi_svd_is_numpys_svd_to_rounding() -> None:
    for a in matrices():
        m, n = a.shape
        u, s, w = jacobi_svd(a)
        ref = np.linalg.svd(a, compute_uv=False)
        top = max(float(ref[0]), 1e-300)
        expect = np.zeros(m)
        expect[:ref.size] = ref
        np.testing.assert_allclose(s, expect, rtol=0, atol=1e-14 * top)  # descending, as numpy
        np.testing.assert_allclose(u @ w, a, rtol=0, atol=1e-14 * top)  # A = U (Σ Vᵀ)
        np.testing.assert_allclose(u.T @ u, np.eye(m), rtol=0, atol=1e-14)
        np.testing.assert_allclose(w @ w.T, np.diag(s * s), rtol=0, atol=1e-14 * top * top)


def test_small_singular_values_keep_their_digits() -> None:
    # what the squared route (eigenvalues of AAᵀ, whose rounding is ~1e-16 of σ_max²) cannot
    # do: σ = 1e-8·σ_max to better than 1e-6 relative, so pinv's cutoff sees the right value
    rng = np.random.default_rng(2)
    for ratio in (1e-6, 1e-8, 1e-9):
        _, s, _ = jacobi_svd(with_singular_values(rng, 3, 40, np.array([1.0, 0.5, ratio])))
        assert s[2] == pytest.approx(ratio, rel=1e-6)


def kinds_of(groups: list[int]) -> np.ndarray:
    """Row kinds from group sizes: 2 a position (0.0, 0.0), 1 an orientation (1.0)."""
    return np.array([k for g in groups for k in ((0.0, 0.0) if g == 2 else (1.0,))])


def slices_of(groups: list[int]) -> list[slice]:
    out, r = [], 0
    for g in groups:
        out.append(slice(r, r + g))
        r += g
    return out


def compiled_step(method: int, jac: np.ndarray, free: np.ndarray, e: np.ndarray,
                  gamma: float, kinds: np.ndarray) -> np.ndarray:
    m, n = jac.shape
    dq = np.full(n, np.nan)
    scratch = np.empty((m + 3, max(m, n)))  # the step's sw rows: J's copy, then σ
    _svd_step(method, jac, free, e, gamma, np.empty((m, m)), kinds, dq, scratch)
    return dq


@pytest.mark.parametrize("method", [PINV, SDLS])
def test_the_compiled_steps_are_the_numpy_steps(method: int) -> None:
    # random task Jacobians of 1-3 targets (with orientations), some joints not free, some
    # nearly singular; the numpy step sees the not-free columns zeroed, as the loop gives them
    rng = np.random.default_rng(11)
    for case in range(200):
        groups: list[int] = []
        for _ in range(int(rng.integers(1, 4))):
            groups += [2, 1] if rng.random() < 0.4 else [2]
        m, n = sum(groups), int(rng.integers(1, 12))
        jac = rng.normal(size=(m, n)) * 0.1
        if case % 4 == 0:  # nearly singular: the σ down to 1e-7 of the largest
            jac = with_singular_values(rng, m, n, np.geomspace(0.3, 3e-8, m)) if n >= m else jac
        free = (rng.random(n) < 0.8).astype(float)
        e = rng.normal(size=m) * 0.05
        gamma = float(rng.uniform(0.1, 1.0))
        got = compiled_step(method, jac, free, e, gamma, kinds_of(groups))
        jf = jac * free
        want = pinv_step(jf, e) if method == PINV else sdls_step(jf, e, slices_of(groups), gamma)
        # two SVDs of a Jacobian with σ_max/σ_min ~ 1e7 may differ by ~κε ~ 1e-9 of the step
        scale = max(1.0, float(np.abs(want).max()))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-7 * scale)
        assert np.all(got[free == 0.0] == 0.0)


def test_pinv_and_sdls_kernels_are_their_own_specialisation() -> None:
    # the SVD is compiled only into kernels whose parameters are read-only (pinv's, sdls's):
    # dls's kernel, handed pinv's code in a writable array, has no SVD to run and says so
    arm = Arm.serial([0.1, 0.1])
    for method in ("dls", "transpose", "pinv", "sdls"):
        prm = step.params(arm.base, SolverSettings(method=method))
        assert prm.flags.writeable == (method in ("dls", "transpose"))
    writable = step.params(arm.base, SolverSettings(method="pinv")).copy()
    tgt = step.pack_targets([Target(1, (0.1, 0.1))])
    ws = np.empty(step.work_size(2, 2))
    with pytest.raises(ValueError, match="read-only parameters"):
        step.run(*step.arm_arrays(arm), tgt, writable, np.array([0.3, 0.3]), np.empty((0, 2)),
                 0, np.empty(2), ws)


AROUND = Path(__file__).resolve().parents[2] / "config" / "problems" / "avoid_around.yaml"


@pytest.mark.parametrize("method", ["sdls", "pinv"])
def test_solve_among_obstacles_with_an_svd_method(tmp_path, capsys, method: str) -> None:
    # the README's obstacle problems (a squeeze, a wall the planner goes over, a notch)
    path = tmp_path / "around.yaml"
    path.write_text(AROUND.read_text().replace("avoidance: constraint",
                                               f"avoidance: constraint, method: {method}"))
    code = main(["solve", str(path), "--json"])
    out = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert code == 0 and len(out) == 3
    for problem in out:
        assert problem["status"] == "reached" and problem["error"] <= 1e-4
        assert problem["min_clearance"] >= 0.01 - 1e-6


@pytest.mark.slow
def test_a_dls_solve_compiles_no_svd(tmp_path) -> None:
    # a cold cache, a dls solve: the SVD's kernels must not have been compiled along with it
    code = ("from armctl.kinematics.solve import solve_free; "
            "from armctl.kinematics.model import Arm; "
            "from armctl.kinematics.settings import SolverSettings; "
            "from armctl.kinematics.targets import Target; "
            "from armctl.kinematics.numeric import row_svd; "
            "from armctl.kinematics.ik import svd_methods; "
            "r = solve_free(Arm.serial([0.1, 0.1]), [0.3, 0.3], [Target(1, (0.1, 0.1))], "
            "SolverSettings(method='dls')); "
            "print(r.status, len(row_svd.signatures), len(svd_methods._svd_step.signatures))")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["NUMBA_CACHE_DIR"] = str(tmp_path)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=600, check=True)
    assert out.stdout.split() == ["reached", "0", "0"]
