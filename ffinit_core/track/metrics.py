"""Win. ATE and Traj. ATE as the paper defines them (DESIGN.md §7), with their alignment.

ATE = RMSE of the positions after a 4-DoF alignment (yaw about G's z axis + translation) of
the estimate onto the truth, **no scale**: a scale or gravity error of the initializer
shows. The 4-DoF least-squares alignment has a closed form: with centred positions e_k
(estimate) and g_k (truth),

    yaw = atan2(Σ (e_x g_y − e_y g_x), Σ (e_x g_x + e_y g_y)),   t = mean(g) − R_z(yaw) mean(e).

The paper's tables give ATE as °/m: ``ate_rot_deg`` is the RMSE of the angle of
R_trueᵀ R_z R_est under the same alignment (a gravity tilt, which the alignment cannot
remove, shows there first). Writing the *aligned* estimate as a TUM file lets
``evo_ape tum truth.tum aligned.tum`` (no ``-a``: evo's alignment is a full 6-DoF Umeyama,
which would absorb a tilt) reproduce ate_rmse, and ``-r angle_deg`` ate_rot_deg.
"""

from __future__ import annotations

import numpy as np


def rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _finite_rows(*arrays: np.ndarray) -> np.ndarray:
    ok = np.ones(np.asarray(arrays[0]).shape[0], dtype=bool)
    for a in arrays:
        a = np.asarray(a, float)
        ok &= np.all(np.isfinite(a.reshape(a.shape[0], -1)), axis=1)
    return ok


def align_4dof(p_est: np.ndarray, p_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R [3,3], t [3]) minimizing Σ |R p_est + t − p_true|² with R a rotation about z.

    p_est, p_true [M,3] in their own gravity-aligned frames (z up), corresponding rows, all
    finite, M ≥ 1.
    """
    e = np.asarray(p_est, float)
    g = np.asarray(p_true, float)
    if e.shape != g.shape or e.ndim != 2 or e.shape[1] != 3 or e.shape[0] < 1:
        raise ValueError(f"positions [M,3] of equal shape expected, got {e.shape} and {g.shape}")
    ec, gc = e - e.mean(0), g - g.mean(0)
    yaw = np.arctan2(
        np.sum(ec[:, 0] * gc[:, 1] - ec[:, 1] * gc[:, 0]),
        np.sum(ec[:, 0] * gc[:, 0] + ec[:, 1] * gc[:, 1]),
    )
    R = rot_z(float(yaw))
    return R, g.mean(0) - R @ e.mean(0)


def aligned_errors(
    p_est: np.ndarray, p_true: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(R, t, per-row position error [M]) after aligning all finite rows (NaN elsewhere)."""
    e, g = np.asarray(p_est, float), np.asarray(p_true, float)
    ok = _finite_rows(e, g)
    err = np.full(e.shape[0], np.nan)
    if not np.any(ok):
        return np.eye(3), np.zeros(3), err
    R, t = align_4dof(e[ok], g[ok])
    err[ok] = np.linalg.norm(e[ok] @ R.T + t - g[ok], axis=1)
    return R, t, err


def ate_rmse(p_est: np.ndarray, p_true: np.ndarray) -> float:
    """Position RMSE [m] after align_4dof of the finite rows (NaN if none)."""
    _, _, err = aligned_errors(p_est, p_true)
    ok = np.isfinite(err)
    return float(np.sqrt(np.mean(err[ok] ** 2))) if np.any(ok) else float("nan")


def ate_rot_deg(
    p_est: np.ndarray, R_est: np.ndarray, p_true: np.ndarray, R_true: np.ndarray
) -> float:
    """Orientation RMSE [deg] under the position alignment: angle of R_trueᵀ (R_z R_est) per
    row (R_* [M,3,3]; rows with a non-finite value dropped)."""
    e, g = np.asarray(p_est, float), np.asarray(p_true, float)
    Re, Rg = np.asarray(R_est, float), np.asarray(R_true, float)
    ok = _finite_rows(e, g, Re, Rg)
    if not np.any(ok):
        return float("nan")
    R, _ = align_4dof(e[ok], g[ok])
    D = np.einsum("nji,jk,nkl->nil", Rg[ok], R, Re[ok])
    cos = np.clip((np.trace(D, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.sqrt(np.mean(np.arccos(cos) ** 2))))


def apply_alignment(
    R: np.ndarray, t: np.ndarray, p_est: np.ndarray, R_est: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The estimate moved by the alignment: p' = R p + t, R' = R R_est."""
    p = np.asarray(p_est, float) @ np.asarray(R).T + t
    return p, np.einsum("ij,njk->nik", R, np.asarray(R_est, float))
