"""New landmarks from KLT tracks and the current keyframe pose estimates, all at once.

Linear triangulation in G: each observation gives the ray o_k + λ d_k (camera centre
o_k = p_G_Ck, unit direction d_k = R_G_Ck x_k / |x_k|, x_k = K⁻¹ [u, v, 1]); the point
closest to all rays in the least-squares sense solves

    Σ (I − d_k d_kᵀ) P = Σ (I − d_k d_kᵀ) o_k.

Gates (a bad landmark costs more than a missing one): the widest angle between two rays
≥ min_parallax_deg, every depth in [min_depth, max_depth], every reprojection ≤ max_reproj_px.
``triangulate_many`` does every candidate track of a keyframe in one pass (tracks padded to
the longest, a mask marks the real observations); ``triangulate`` is one track.
"""

from __future__ import annotations

import numpy as np

#: a normal matrix Σ (I − d dᵀ) whose smallest eigenvalue is below this has (nearly)
#: parallel rays, whatever the parallax gate says
MIN_NORMAL_EIG = 1e-9


def triangulate_many(
    R_G_C: np.ndarray,
    p_G_C: np.ndarray,
    px: np.ndarray,
    mask: np.ndarray,
    K: np.ndarray,
    min_parallax_deg: float,
    max_reproj_px: float,
    min_depth_m: float,
    max_depth_m: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(P_G [m,3], ok [m]) for m tracks observed by cameras R_G_C [m,n,3,3], p_G_C [m,n,3]
    at px [m,n,2], mask [m,n] the real observations (at least 2 for a point); ok False where
    a gate fails (P is then meaningless)."""
    m, n = mask.shape
    if m == 0:
        return np.zeros((0, 3)), np.zeros(0, bool)
    w = mask.astype(float)
    x = np.concatenate([px, np.ones((m, n, 1))], axis=2) @ np.linalg.inv(K).T
    d = np.einsum("mnij,mnj->mni", R_G_C, x)
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    cos = np.einsum("mai,mbi->mab", d, d)
    pair = mask[:, :, None] & mask[:, None, :]
    cos_min = np.where(pair, cos, 1.0).min(axis=(1, 2))
    ok = (mask.sum(axis=1) >= 2) & (np.degrees(np.arccos(np.clip(cos_min, -1.0, 1.0)))
                                    >= min_parallax_deg)  # fmt: skip
    A = w[:, :, None, None] * (np.eye(3) - d[:, :, :, None] * d[:, :, None, :])
    A_sum, b_sum = A.sum(axis=1), np.einsum("mnij,mnj->mi", A, p_G_C)
    ok &= np.linalg.eigvalsh(A_sum)[:, 0] > MIN_NORMAL_EIG
    A_sum[~ok] = np.eye(3)  # keep the batched solve regular; these are refused anyway
    P = np.linalg.solve(A_sum, b_sum[:, :, None])[:, :, 0]
    P_C = np.einsum("mnji,mnj->mni", R_G_C, P[:, None, :] - p_G_C)  # R_C_G (P - p)
    z = P_C[:, :, 2]
    depth_ok = (z >= min_depth_m) & (z <= max_depth_m)
    ok &= np.all(depth_ok | ~mask, axis=1)
    z_safe = np.where(depth_ok, z, 1.0)
    uv = (P_C @ K.T)[:, :, :2] / z_safe[:, :, None]
    err = np.linalg.norm(uv - px, axis=2)
    ok &= np.all((err <= max_reproj_px) | ~mask, axis=1)
    return P, ok


def triangulate(
    R_G_C: np.ndarray,
    p_G_C: np.ndarray,
    px: np.ndarray,
    K: np.ndarray,
    min_parallax_deg: float,
    max_reproj_px: float,
    min_depth_m: float,
    max_depth_m: float,
) -> np.ndarray | None:
    """P_G [3] from observations px [n,2] by cameras (R_G_C [n,3,3], p_G_C [n,3]), or None
    when a gate fails."""
    n = px.shape[0]
    if n < 2:
        return None
    P, ok = triangulate_many(
        R_G_C[None], p_G_C[None], px[None], np.ones((1, n), bool), K,
        min_parallax_deg, max_reproj_px, min_depth_m, max_depth_m,
    )  # fmt: skip
    return P[0] if ok[0] else None
