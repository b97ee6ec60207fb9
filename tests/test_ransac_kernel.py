"""The compiled RANSAC pieces (init/ransac_kernel.py) against independent truths: the
eigen-decomposition reconstructs its matrix, the LU solve its right-hand side, the
constrained solve returns the exact state of a noise-free system, and with noise the numpy
reference's answer (linear.py, LAPACK) to rounding."""

from __future__ import annotations

import numpy as np
import pytest

from ffinit_core.init import linear
from ffinit_core.init import ransac_kernel as kern

G = 9.81


def test_jacobi_eigh_reconstructs_symmetric_matrices_with_ascending_eigenvalues():
    rng = np.random.default_rng(5)
    cases = [np.diag([1.0, 1.0, 2.0]), np.diag([3.0, -1.0, 2.0]), np.eye(3), np.zeros((3, 3))]
    for _ in range(2000):
        X = rng.standard_normal((3, 3)) * 10 ** rng.uniform(-3, 3)
        cases.append(X @ X.T if rng.random() < 0.5 else X + X.T)
    for D in cases:
        w, Q = kern._eigh3(D)
        scale = max(np.abs(D).max(), 1e-300)
        assert np.all(np.diff(w) >= 0)
        assert np.abs(Q.T @ Q - np.eye(3)).max() < 1e-14
        assert np.abs(Q @ np.diag(w) @ Q.T - D).max() < 1e-14 * scale
        assert np.abs(w - np.linalg.eigvalsh(D)).max() < 1e-14 * scale


def test_lu_solve_and_determinant():
    rng = np.random.default_rng(1)
    for _ in range(200):
        A = rng.standard_normal((4, 4))
        X = rng.standard_normal((4, 3))
        sol, det = kern._lu_solve(A.copy(), A @ X)
        assert np.abs(sol - X).max() < 1e-9 * max(1.0, np.abs(X).max())
        assert det == pytest.approx(np.linalg.det(A), rel=1e-12)
    singular = np.array([[1.0, 2, 0, 0], [2, 4, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    assert kern._lu_solve(singular, np.ones((4, 1)))[1] == 0.0


def _system(rng, M: int, noise: float):
    A = rng.standard_normal((2 * M, 7))
    g = rng.standard_normal(3)
    x = np.r_[rng.uniform(0.5, 2.0), rng.standard_normal(3), G * g / np.linalg.norm(g)]
    return A, A @ x + noise * rng.standard_normal(2 * M), x


def test_constrained_solve_is_exact_on_a_noise_free_system_and_numpys_with_noise():
    rng = np.random.default_rng(7)
    for trial in range(50):
        A, b, x_true = _system(rng, 40, 0.0 if trial % 2 == 0 else 0.05)
        outer, rhs = kern.sample_blocks(A, b)
        N, r = outer.sum(axis=0), rhs.sum(axis=0)
        x, lam = kern.solve_normal(N, r, G, 0.0, True)
        assert np.linalg.norm(x[4:]) == pytest.approx(G, rel=1e-14)
        if trial % 2 == 0:  # the unconstrained optimum already has |g| = G
            assert np.abs(x - x_true).max() < 1e-9 and abs(lam) < 1e-8
        x_np, lam_np = linear.solve_constrained_normal(N, r, G, return_lam=True)
        assert np.abs(x - x_np).max() < 1e-10 * np.abs(x_np).max()
        assert lam == pytest.approx(lam_np, rel=1e-8, abs=1e-10)


def test_batched_subsets_match_the_numpy_batch_and_flag_singular_ones():
    rng = np.random.default_rng(3)
    A, b, _ = _system(rng, 60, 0.05)
    outer, rhs = kern.sample_blocks(A, b)
    masks = rng.random((12, 60)) < 0.2
    masks[0] = False  # nothing: singular
    X, lam = kern.solve_subsets(outer, rhs, masks, G)
    X_np, lam_np = linear.solve_constrained_batch(
        *linear.normal_equations(A, b, masks), G, return_lam=True
    )
    assert np.all(np.isnan(X[0])) and np.all(np.isnan(X_np[0]))
    ok = ~np.isnan(X_np[:, 0])
    assert np.array_equal(ok, ~np.isnan(X[:, 0]))
    assert np.abs(X[ok] - X_np[ok]).max() < 1e-10 * np.abs(X_np[ok]).max()
