"""The feature-free linear system and its ||g||-constrained solve (paper Eq. 10, DESIGN §5).

State x = [s, v_I0, g_I0] (7). For sample k of keyframe i with normalized coordinates (u, v)
and predicted point p̄ in C0:

    H      = [[1, 0, -u], [0, 1, -v]] @ R_C_I @ R_Ii_I0                      (2x3)
    A_ik   = H @ [R_I_C p̄, -Δt_i I, ½ Δt_i² I]                             (2x7)
    b_ik   = H @ (alpha_i + R_I0_Ii p_I_C - p_I_C)                         (2)

Both rows are weighted by sqrt(conf). The constrained solve eliminates [s, v] (Schur
complement) to a 3x3 problem min g'Dg - 2d'g s.t. |g| = 9.81, whose minimiser is
g = (D - λI)^-1 d with λ the smallest real eigenvalue of [[D, -I], [-d d'/|g|², D]].

A batched variant solves B systems given by their normal equations at once (RANSAC): there the
same λ is found as the smallest root of the secular equation sum e_j²/(Λ_j - λ)² = |g|²
(D = Q Λ Q', e = Q' d), which is the same number but needs only a batched 3x3 eigh.
"""

from __future__ import annotations

import numpy as np

from ffinit_core.init import checks
from ffinit_core.init.records import (
    Failure,
    LinearSolution,
    LinearSystem,
    Preintegration,
    Samples,
)

#: Columns of x: scale, velocity (3), gravity (3).
N_STATE = 7
_BLOCK = 4  # [s, v] block eliminated by the Schur complement


def _H(samples: Samples, preint: Preintegration, R_C_I: np.ndarray) -> np.ndarray:
    """H [M,3,3]: rows [1,0,-u], [0,1,-v], [0,0,1] times R_C_I R_Ii_I0, for every sample.

    The first two rows are the paper's H; the third gives the sample's depth in its camera.
    """
    M = len(samples)
    P = np.zeros((M, 3, 3))
    P[:, 0, 0] = 1.0
    P[:, 1, 1] = 1.0
    P[:, 2, 2] = 1.0
    P[:, 0, 2] = -samples.uv[:, 0]
    P[:, 1, 2] = -samples.uv[:, 1]
    R_Ii_I0 = np.transpose(preint.R_I0_Ii, (0, 2, 1))[samples.frame]  # [M,3,3]
    return P @ (R_C_I[None] @ R_Ii_I0)


def build_linear_system(samples: Samples, preint: Preintegration, calib, config) -> LinearSystem:
    """Stack the 2 rows of every sample (DESIGN §5) and analyse rank and conditioning.

    calib: anything with R_I_C [3,3] and p_I_C [3] (types.Calibration). config: InitConfig
    (rank_rtol). Returns unweighted A [2M,7], b [2M] with the row weights sqrt(conf) beside.
    """
    R_I_C = np.asarray(calib.R_I_C, dtype=float)
    p_I_C = np.asarray(calib.p_I_C, dtype=float)
    M = len(samples)
    H = _H(samples, preint, R_I_C.T)  # [M,3,3]
    dt = preint.dt_s[samples.frame]  # [M]
    A = np.empty((M, 3, N_STATE))
    A[:, :, 0] = np.einsum("mij,mj->mi", H, samples.points_C0.astype(float) @ R_I_C.T)
    A[:, :, 1:4] = -dt[:, None, None] * H
    A[:, :, 4:7] = 0.5 * (dt**2)[:, None, None] * H
    # alpha_i + R_I0_Ii p_I_C - p_I_C per frame, then per sample
    c_frame = preint.alpha_I0 + preint.R_I0_Ii @ p_I_C - p_I_C  # [N,3]
    b = np.einsum("mij,mj->mi", H, c_frame[samples.frame])
    w = np.repeat(np.sqrt(np.maximum(samples.conf.astype(float), 0.0)), 2)
    system = analyse_system(
        A[:, :2].reshape(2 * M, N_STATE), b[:, :2].reshape(2 * M), w, config.linear.rank_rtol
    )
    system.depth_A = A[:, 2].copy()
    system.depth_b = b[:, 2].copy()
    return system


def analyse_system(A: np.ndarray, b: np.ndarray, w: np.ndarray, rank_rtol: float) -> LinearSystem:
    """Singular values / condition numbers of the weighted A and of its [s, v] block."""
    Aw = A * w[:, None]
    if Aw.shape[0] == 0:
        sv = np.zeros(N_STATE)
        svb = np.zeros(_BLOCK)
    else:
        sv = np.linalg.svd(Aw, compute_uv=False)
        svb = np.linalg.svd(Aw[:, :_BLOCK], compute_uv=False)
    sv = np.pad(sv, (0, N_STATE - sv.shape[0]))
    svb = np.pad(svb, (0, _BLOCK - svb.shape[0]))
    rank = int(np.sum(sv > rank_rtol * sv[0])) if sv[0] > 0 else 0
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    cond_b = float(svb[0] / svb[-1]) if svb[-1] > 0 else float("inf")
    return LinearSystem(A, b, w, sv, svb, cond, cond_b, rank)


def check_rank(
    system: LinearSystem, config, sample_mask: np.ndarray | None = None
) -> Failure | None:
    """lin.rank_deficient when A has rank < 7, lin.ill_conditioned when its [s, v] block is
    badly conditioned.

    With sample_mask (the RANSAC inliers) the rows of those samples are checked instead: an
    inlier set from a single keyframe besides keyframe 0 has rank 4 (paper supp., two
    images) even when A has rank 7.
    """
    what, note = "linear system", ""
    if sample_mask is not None:
        rows = np.repeat(np.asarray(sample_mask, dtype=bool), 2)
        system = analyse_system(
            system.A[rows], system.b[rows], system.weights[rows], config.linear.rank_rtol
        )
        what, note = "linear system of the RANSAC inliers", "RANSAC inliers"
    fail = checks.gate(
        "lin.rank_deficient",
        system.rank,
        N_STATE,
        lambda: (
            f"{what} has rank {system.rank} < {N_STATE} "
            f"(smallest singular value {system.singular_values[-1]:.3g})"
        ),
        note=note,
    )
    if fail is not None:
        return fail
    max_cond = config.accept.max_cond_block
    return checks.gate(
        "lin.ill_conditioned",
        system.cond_block,
        max_cond,
        lambda: f"[s, v] block condition number {system.cond_block:.3g} > {max_cond:.3g} ({what})",
        note=note,
    )


# ----------------------------------------------------------------------------------------
# constrained solve


def _schur(N: np.ndarray, r: np.ndarray):
    """Eliminate [s, v] from normal equations N [..,7,7], r [..,7] -> D [..,3,3], d [..,3]."""
    N11 = N[..., :_BLOCK, :_BLOCK]
    N12 = N[..., :_BLOCK, _BLOCK:]
    N22 = N[..., _BLOCK:, _BLOCK:]
    r1 = r[..., :_BLOCK]
    r2 = r[..., _BLOCK:]
    # One solve for [N12 | r1] keeps it a single batched LAPACK call.
    rhs = np.concatenate([N12, r1[..., None]], axis=-1)
    sol = np.linalg.solve(N11, rhs)
    X12 = sol[..., :3]
    y1 = sol[..., 3]
    N21 = np.swapaxes(N12, -1, -2)
    D = N22 - N21 @ X12
    d = r2 - np.einsum("...ij,...j->...i", N21, y1)
    D = 0.5 * (D + np.swapaxes(D, -1, -2))
    return D, d, X12, y1


def _lambda_eig(D: np.ndarray, d: np.ndarray, gravity: float) -> float:
    """Smallest real eigenvalue of [[D, -I], [-d d'/g², D]] (DESIGN §5)."""
    Mq = np.zeros((6, 6))
    Mq[:3, :3] = D
    Mq[:3, 3:] = -np.eye(3)
    Mq[3:, :3] = -np.outer(d, d) / gravity**2
    Mq[3:, 3:] = D
    ev = np.linalg.eigvals(Mq)
    real = ev.real[np.abs(ev.imag) <= 1e-9 * max(1.0, float(np.max(np.abs(ev))))]
    if real.size == 0:  # pragma: no cover - the smallest root is always real
        real = ev.real
    return float(np.min(real))


def _secular_g(D: np.ndarray, d: np.ndarray, gravity: float, lam0: np.ndarray | None = None):
    """Minimiser of g'Dg - 2d'g on |g| = gravity, batched over leading axes.

    Solves sum e_j² / (Λ_j - λ)² = gravity² for the root left of Λ_min by Newton steps on
    1/|g(λ)| - 1/gravity (concave there, so steps from the left never overshoot).
    """
    with np.errstate(all="ignore"):  # singular RANSAC hypotheses come out as NaN rows
        return _secular_g_impl(D, d, gravity, lam0)


def _secular_g_impl(D, d, gravity, lam0):
    lam_D, Q = np.linalg.eigh(D)  # ascending
    e = np.einsum("...ji,...j->...i", Q, d)
    en = np.sqrt((e * e).sum(axis=-1))  # |e|, as np.linalg.norm without its overhead
    lo = lam_D[..., 0] - en / gravity  # f(lo) <= g²: left of (or at) the root
    cap = lam_D[..., 0] - 1e-15 * np.maximum(1.0, np.abs(lam_D[..., 0]))
    # A start at or right of Λ_min (lam0 rounded up in a near hard case) would divide by
    # zero and end in NaN: start from the safe bracket lo instead.
    lam = lo if lam0 is None else np.where(np.isfinite(lam0) & (lam0 < cap), lam0, lo)
    # Newton stops when no step exceeds 1e-13 of the bracket's scale (NaN rows: singular
    # hypotheses, count as done). Few numpy calls per step: with 3x3 systems their overhead,
    # not the arithmetic, is the cost (RANSAC solves batches of them).
    tol = 1e-13 * np.maximum(1.0, np.maximum(np.abs(lo), np.abs(cap)))
    for _ in range(40):
        den = lam_D - lam[..., None]
        q = e / den
        q2 = q * q
        f = q2.sum(axis=-1)
        # λ += f (1 - |g|/G) / (f'/2), f' = 2 sum q2/den: Newton on 1/|g(λ)| - 1/G
        new = np.minimum(lam + f * (1.0 - np.sqrt(f) / gravity) / (q2 / den).sum(axis=-1), cap)
        step = np.abs(new - lam)
        lam = new
        if not (step > tol).any():
            break
    den = lam_D - lam[..., None]
    den = np.where(np.abs(den) < 1e-300, 1e-300, den)
    g = np.einsum("...ij,...j->...i", Q, e / den)
    nrm = np.sqrt((g * g).sum(axis=-1, keepdims=True))
    g = g * (gravity / np.where(nrm > 0, nrm, 1.0))
    return g, lam


def solve_constrained(A_w: np.ndarray, b_w: np.ndarray, gravity: float = 9.81) -> np.ndarray:
    """x = [s, v, g] minimising |A_w x - b_w|² subject to |g| = gravity.

    λ from the 6x6 eigenproblem of DESIGN §5, then polished by Newton steps on the secular
    equation so |g| = gravity holds to machine precision.
    """
    N = A_w.T @ A_w
    r = A_w.T @ b_w
    D, d, X12, y1 = _schur(N, r)
    lam = _lambda_eig(D, d, gravity)
    g, _ = _secular_g(D, d, gravity, np.asarray(lam))
    y = y1 - X12 @ g
    return np.concatenate([y, g])


def solve_constrained_normal(
    N: np.ndarray,
    r: np.ndarray,
    gravity: float = 9.81,
    lam0: float | None = None,
    return_lam: bool = False,
):
    """x minimising x'Nx - 2r'x subject to |x[-3:]| = gravity, for any number of unknowns
    before g (the baselines' systems: Dong-Si's [v, g], Dep.(AB)'s affines, v and g).

    The unknowns before g are eliminated (Schur complement) to the same 3x3 problem as
    solve_constrained. Raises numpy.linalg.LinAlgError when their block is singular.
    lam0: the multiplier λ of a nearby system to start Newton from instead of the 6x6
    eigenproblem (RANSAC's refits: the previous refit's; Newton converges from any start
    left of Λ_min, a worse one falls back to the safe bracket). return_lam: (x, λ).
    """
    N = np.asarray(N, dtype=float)
    r = np.asarray(r, dtype=float)
    k = N.shape[0] - 3
    if k > 0:
        sol = np.linalg.solve(N[:k, :k], np.concatenate([N[:k, k:], r[:k, None]], axis=1))
        X12, y1 = sol[:, :3], sol[:, 3]
        D = N[k:, k:] - N[k:, :k] @ X12
        d = r[k:] - N[k:, :k] @ y1
    else:
        X12, y1 = np.zeros((0, 3)), np.zeros(0)
        D, d = N.copy(), r.copy()
    D = 0.5 * (D + D.T)
    if lam0 is None or not np.isfinite(lam0):
        lam0 = _lambda_eig(D, d, gravity)
    g, lam = _secular_g(D, d, gravity, np.asarray(lam0))
    x = np.concatenate([y1 - X12 @ g, g])
    return (x, float(lam)) if return_lam else x


def sample_blocks(A_w: np.ndarray, b_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample blocks of the normal equations: outer [M,49] = A_ik'A_ik (flattened 7x7),
    rhs [M,7] = A_ik'b_ik, from the weighted rows A_w [2M,7], b_w [2M] (2 rows per sample).

    Built once per system; the normal equations of any subset are then a masked sum of them.
    """
    M = A_w.shape[0] // 2
    a0, a1 = A_w[0::2], A_w[1::2]  # the two rows of every sample
    outer = a0[:, :, None] * a0[:, None, :] + a1[:, :, None] * a1[:, None, :]
    rhs = a0 * b_w[0::2, None] + a1 * b_w[1::2, None]
    return outer.reshape(M, N_STATE * N_STATE), rhs


def subset_normal_equations(blocks: tuple[np.ndarray, np.ndarray], sample_mask: np.ndarray):
    """N [..,7,7], r [..,7] of the subsets in sample_mask [.., M] (bool or 0/1 weights):
    one matrix product over the blocks of ``sample_blocks``."""
    outer, rhs = blocks
    W = sample_mask.astype(float)
    N = (W @ outer).reshape(*W.shape[:-1], N_STATE, N_STATE)
    return N, W @ rhs


def normal_equations(A_w: np.ndarray, b_w: np.ndarray, sample_mask: np.ndarray):
    """Normal equations of many row subsets at once.

    sample_mask [B, M] (bool or 0/1 weights) over samples (2 rows each) -> N [B,7,7], r [B,7].
    One matrix product over per-sample outer products: the batched core of RANSAC.
    """
    return subset_normal_equations(sample_blocks(A_w, b_w), sample_mask)


def solve_constrained_batch(
    N: np.ndarray, r: np.ndarray, gravity: float = 9.81, return_lam: bool = False
):
    """Batched constrained solve from normal equations N [B,7,7], r [B,7] -> X [B,7]
    (and the multipliers λ [B] with return_lam).

    Singular systems give NaN rows instead of raising (RANSAC just discards them).
    """
    B = N.shape[0]
    X = np.full((B, N_STATE), np.nan)
    lam = np.full(B, np.nan)
    # Regularise nothing: detect singular [s, v] blocks by their determinant scale instead.
    N11 = N[:, :_BLOCK, :_BLOCK]
    scale = np.maximum(np.abs(np.diagonal(N11, axis1=1, axis2=2)).max(axis=1), 1e-300)
    ok = np.abs(np.linalg.det(N11 / scale[:, None, None])) > 1e-13
    if np.any(ok):
        D, d, X12, y1 = _schur(N[ok], r[ok])
        # Newton from λ = 0, the multiplier of the unconstrained optimum, near the root when
        # its |g| is near G (RANSAC's subsets of good data): 4-5 steps where the safe
        # bracket takes 6-8; it converges from either side of the root (left of Λ_min)
        g, lam[ok] = _secular_g(D, d, gravity, np.zeros(D.shape[0]))
        y = y1 - np.einsum("bij,bj->bi", X12, g)
        X[ok] = np.concatenate([y, g], axis=1)
    return (X, lam) if return_lam else X


def solve_system(
    system: LinearSystem, sample_mask: np.ndarray | None, gravity: float
) -> np.ndarray:
    """Weighted constrained solve over the samples in sample_mask (all when None)."""
    A_w = system.A * system.weights[:, None]
    b_w = system.b * system.weights
    if sample_mask is not None:
        rows = np.repeat(np.asarray(sample_mask, dtype=bool), 2)
        A_w, b_w = A_w[rows], b_w[rows]
    return solve_constrained(A_w, b_w, gravity)


def sample_residuals(system: LinearSystem, x: np.ndarray, weighted: bool = False) -> np.ndarray:
    """2-row residual norm |A_ik x - b_ik| per sample [M] (x [7]) or [B,M] (x [B,7])."""
    R = np.asarray(x) @ system.A.T - system.b  # [.., 2M]
    if weighted:
        R = R * system.weights
    R = R.reshape(*R.shape[:-1], -1, 2)
    return np.sqrt((R * R).sum(axis=-1))


def sample_depths(system: LinearSystem, x: np.ndarray) -> np.ndarray | None:
    """Depth of each sample in the camera that sees it, [M] or [B,M]; None if not built."""
    if system.depth_A is None or system.depth_b is None:
        return None
    return np.asarray(x) @ system.depth_A.T - system.depth_b


def mean_weighted_residual(system: LinearSystem, x: np.ndarray, sample_mask=None) -> float:
    """Mean |weighted row residual| over the rows of the samples in sample_mask."""
    r = np.abs((system.A @ x - system.b) * system.weights)
    if sample_mask is not None:
        r = r[np.repeat(np.asarray(sample_mask, dtype=bool), 2)]
    return float(np.mean(r)) if r.size else float("inf")


# ----------------------------------------------------------------------------------------
# from x to keyframe states


def gravity_aligned_rotation(g_I0: np.ndarray) -> np.ndarray:
    """R_G_I0 with z_G along g_I0 (g_G = [0, 0, +|g|]); yaw chosen by Gram-Schmidt on x_I0."""
    z = g_I0 / np.linalg.norm(g_I0)
    e = np.array([1.0, 0.0, 0.0])
    if abs(z @ e) > 0.9:  # x_I0 nearly vertical: start from y instead
        e = np.array([0.0, 1.0, 0.0])
    x = e - (e @ z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    # Rows are G's axes expressed in I0: R_G_I0 maps I0 vectors into G.
    return np.stack([x, y, z], axis=0)


def linear_solution(
    x: np.ndarray,
    preint: Preintegration,
    mean_residual: float = float("nan"),
) -> LinearSolution:
    """Keyframe states in G (origin at I0) from x = [s, v_I0, g_I0] and the preintegration.

    p_I0_Ii = v Δt - ½ g Δt² + alpha_i, v_I0_Ii = v - g Δt + beta_i (all in I0), then rotated
    into G by R_G_I0.
    """
    s = float(x[0])
    v = np.asarray(x[1:4], dtype=float)
    g = np.asarray(x[4:7], dtype=float)
    R_G_I0 = gravity_aligned_rotation(g)
    dt = preint.dt_s[:, None]
    p_I0 = v[None] * dt - 0.5 * g[None] * dt**2 + preint.alpha_I0
    v_I0 = v[None] - g[None] * dt + preint.beta_I0
    return LinearSolution(
        scale=s,
        v_I0=v,
        g_I0=g,
        R_G_I0=R_G_I0,
        R_G_Ii=R_G_I0[None] @ preint.R_I0_Ii,
        p_G_Ii=p_I0 @ R_G_I0.T,
        v_G_Ii=v_I0 @ R_G_I0.T,
        mean_residual=float(mean_residual),
    )
