"""A new landmark from a KLT track and the current keyframe pose estimates.

Linear triangulation in G: each observation gives the ray o_k + λ d_k (camera centre
o_k = p_G_Ck, unit direction d_k = R_G_Ck x_k / |x_k|, x_k = K⁻¹ [u, v, 1]); the point
closest to all rays in the least-squares sense solves

    Σ (I − d_k d_kᵀ) P = Σ (I − d_k d_kᵀ) o_k.

Gates (a bad landmark costs more than a missing one): the widest angle between two rays
≥ min_parallax_deg, every depth in [min_depth, max_depth], every reprojection ≤ max_reproj_px.
"""

from __future__ import annotations

import numpy as np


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
    x = np.linalg.solve(K, np.c_[px, np.ones(n)].T).T  # [n,3] rays in C (z = 1)
    d = np.einsum("nij,nj->ni", R_G_C, x)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    cos = np.clip(d @ d.T, -1.0, 1.0)
    if np.degrees(np.arccos(cos.min())) < min_parallax_deg:
        return None
    A = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
    P = np.linalg.lstsq(A.sum(0), np.einsum("nij,nj->i", A, p_G_C), rcond=None)[0]
    P_C = np.einsum("nji,nj->ni", R_G_C, P[None] - p_G_C)  # R_C_G (P - p)
    z = P_C[:, 2]
    if np.any(z < min_depth_m) or np.any(z > max_depth_m):
        return None
    uv = (P_C @ K.T)[:, :2] / z[:, None]
    if np.max(np.linalg.norm(uv - px, axis=1)) > max_reproj_px:
        return None
    return P
