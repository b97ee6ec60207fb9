"""Dep.(AB): a closed form in gravity, velocity and a per-keyframe affine of the model's depth
(after Merrill et al. 2023, "Fast monocular visual-inertial initialization leveraging learned
single-view depth"; their form and this one in docs/baselines.md).

Merrill et al. replace the feature positions of the Dong-Si system by the scale a and shift b
of the first frame's learned depth, p_f = (a d_f + b) β_f. Here every keyframe j has its own
(a_j, b_j), and every track is *anchored* at its first keyframe j with a depth d_t (bearing
β_t = [u, v, 1] there):

    p_t (I0) = R_I0_Ij (R_I_C (a_j d_t + b_j) β_t + p_I_C) + p_I0_Ij,
    p_I0_Ij  = v dt_j - ½ g dt_j² + α_j.

Each other observation of t, in keyframe i (normalized uv, H_i = [[1,0,-u],[0,1,-v]] R_C_I
R_Ii_I0), gives two rows of H_i (p_t - p_I0_Ii - R_I0_Ii p_I_C) = 0, linear in x = [a_j, b_j
(per anchor keyframe), v_I0, g_I0]:

    H_i [c_t d_t | c_t | (dt_j - dt_i) I | -½ (dt_j² - dt_i²) I] x
        = H_i (α_i - α_j + R_I0_Ii p_I_C - R_I0_Ij p_I_C),   c_t = R_I0_Ij R_I_C β_t.

With every track anchored in keyframe 0 this is the first-frame system (8 unknowns). Solved
with |g| = 9.81 on column-scaled rows (g's columns unscaled: the constraint is on g),
unweighted; the feature positions never appear. A keyframe anchors an affine only with
ANCHOR_MIN_TRACKS tracks seen at another keyframe too.

Scale: a and b trade off over a narrow depth range, so a_0 alone is no scale estimate; the
reported scale is the effective one, median over the anchored tracks of (a_j d_t + b_j) / d_t
(metric depth over predicted depth at the features), scored like FF's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ffinit_core.init import checks
from ffinit_core.init.linear import linear_solution, solve_constrained_normal
from ffinit_core.init.records import Failure, LinearSolution, Preintegration
from ffinit_core.options import InitConfig
from ffinit_core.types import Calibration

#: Tracks a keyframe must anchor (seen at another keyframe too) to carry an affine pair.
ANCHOR_MIN_TRACKS = 3


@dataclass
class AffineSolution:
    """The closed form's affines: anchors [k] keyframes, a [k], b [k] (m); anchor [T] the
    keyframe each track is anchored at (-1: unused); singular values and condition number
    of the column-normalized system; RMS row residual."""

    anchors: np.ndarray
    a: np.ndarray
    b: np.ndarray
    anchor: np.ndarray
    singular_values: np.ndarray
    cond: float
    residual: float

    def affine_of(self, frame: int) -> tuple[float, float] | None:
        hit = np.flatnonzero(self.anchors == frame)
        return None if hit.size == 0 else (float(self.a[hit[0]]), float(self.b[hit[0]]))


def anchors_of(uv: np.ndarray, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(anchor keyframe of every track [T], -1 without one; keyframes that anchor an affine):
    a track's anchor is its first keyframe with a depth, when it is seen at another one too."""
    seen = np.isfinite(uv[..., 0])
    has_d = seen & np.isfinite(depth)
    anchor = np.where(has_d.any(axis=1), np.argmax(has_d, axis=1), -1)
    anchor[seen.sum(axis=1) < 2] = -1
    frames = [j for j in range(uv.shape[1]) if np.sum(anchor == j) >= ANCHOR_MIN_TRACKS]
    anchor[~np.isin(anchor, frames)] = -1
    return anchor, np.asarray(frames, dtype=int)


def dep_ab_system(
    uv: np.ndarray, depth: np.ndarray, preint: Preintegration, calib: Calibration
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rows of the module doc. uv [T,N,2] (NaN: not seen), depth [T,N] the model's depth of
    each observation. Returns (A [R, 2k+6], b [R], anchor [T], anchor keyframes [k])."""
    T, N = uv.shape[:2]
    anchor, frames = anchors_of(uv, depth)
    col = {int(j): 2 * m for m, j in enumerate(frames)}
    n = 2 * len(frames) + 6
    R_C_I = calib.R_I_C.T
    p_I_C = np.asarray(calib.p_I_C, float)
    rows_A, rows_b = [], []
    seen = np.isfinite(uv[..., 0])
    for t in np.flatnonzero(anchor >= 0):
        j = int(anchor[t])
        c = preint.R_I0_Ii[j] @ (calib.R_I_C @ np.r_[uv[t, j], 1.0])
        others = [i for i in np.flatnonzero(seen[t]) if i != j]
        for i in others:
            Pm = np.array([[1.0, 0.0, -uv[t, i, 0]], [0.0, 1.0, -uv[t, i, 1]]])
            H = Pm @ R_C_I @ preint.R_I0_Ii[i].T
            dtj, dti = preint.dt_s[j], preint.dt_s[i]
            A = np.zeros((2, n))
            A[:, col[j]] = H @ (c * depth[t, j])
            A[:, col[j] + 1] = H @ c
            A[:, n - 6 : n - 3] = (dtj - dti) * H
            A[:, n - 3 :] = -0.5 * (dtj**2 - dti**2) * H
            rhs = H @ (preint.alpha_I0[i] - preint.alpha_I0[j]
                       + preint.R_I0_Ii[i] @ p_I_C - preint.R_I0_Ii[j] @ p_I_C)  # fmt: skip
            rows_A.append(A)
            rows_b.append(rhs)
    if not rows_A:
        return np.zeros((0, n)), np.zeros(0), anchor, frames
    return np.concatenate(rows_A), np.concatenate(rows_b), anchor, frames


def solve_dep_ab(
    uv: np.ndarray,
    depth: np.ndarray,
    preint: Preintegration,
    calib: Calibration,
    config: InitConfig,
) -> tuple[LinearSolution, AffineSolution] | Failure:
    """The closed form of the module doc, or the refusal that stops it."""
    A, b, anchor, frames = dep_ab_system(uv, depth, preint, calib)
    n_used = int(np.sum(anchor >= 0))
    n_min = config.baselines.min_features
    fail = checks.gate(
        "obs.too_few_tracks", n_used, n_min,
        f"{n_used} tracks anchored on a depth and seen twice < {n_min}",
        passed=n_used >= n_min and len(frames) > 0, note="anchored on a depth",
        option="baseline_min_features",
    )  # fmt: skip
    if fail is not None:
        return fail
    n = A.shape[1]
    fail = checks.gate(
        "lin.rank_deficient", A.shape[0], n, f"{A.shape[0]} rows < {n} unknowns", note="rows"
    )
    if fail is not None:
        return fail
    norms = np.linalg.norm(A, axis=0)
    sv = np.linalg.svd(A / np.maximum(norms, 1e-300), compute_uv=False)
    rank = int(np.sum(sv > config.linear.rank_rtol * sv[0]))
    fail = checks.gate("lin.rank_deficient", rank, n, f"rank {rank} < {n} unknowns")
    if fail is not None:
        return fail
    cond = float(sv[0] / sv[-1])
    fail = checks.gate(
        "lin.ill_conditioned", cond, config.accept.max_cond_block,
        f"condition number {cond:.3g} of the column-normalized system > "
        f"{config.accept.max_cond_block:.3g}",
    )  # fmt: skip
    if fail is not None:
        return fail
    s = np.where(norms > 0, norms, 1.0)
    s[n - 3 :] = 1.0  # |g| = 9.81 holds for the unscaled g
    As = A / s
    x = solve_constrained_normal(As.T @ As, As.T @ b, config.gravity) / s
    fail = checks.gate(
        "lin.nonfinite", None, None, "the constrained Dep.(AB) solve is not finite",
        passed=bool(np.all(np.isfinite(x))),
    )  # fmt: skip
    if fail is not None:
        return fail
    ab = x[: 2 * len(frames)].reshape(-1, 2)
    residual = float(np.sqrt(np.mean((A @ x - b) ** 2)))
    aff = AffineSolution(frames, ab[:, 0], ab[:, 1], anchor, sv, cond, residual)
    t = np.flatnonzero(anchor >= 0)
    d = depth[t, anchor[t]]
    m = np.searchsorted(frames, anchor[t])
    scale = float(np.median((aff.a[m] * d + aff.b[m]) / d))
    sol = linear_solution(np.r_[scale, x[n - 6 :]], preint, residual)
    return sol, aff


def affine_landmarks(
    aff: AffineSolution, v_I0: np.ndarray, g_I0: np.ndarray, uv: np.ndarray,
    depth: np.ndarray, preint: Preintegration, calib: Calibration,
) -> np.ndarray:  # fmt: skip
    """Positions in I0 [T,3] of the anchored tracks from their depth and their keyframe's
    affine (NaN for tracks without an anchor)."""
    out = np.full((uv.shape[0], 3), np.nan)
    for m, j in enumerate(aff.anchors):
        sel = np.flatnonzero(aff.anchor == j)
        beta = np.c_[uv[sel, j], np.ones(sel.size)]
        z = aff.a[m] * depth[sel, j] + aff.b[m]
        P_I = (beta * z[:, None]) @ calib.R_I_C.T + calib.p_I_C
        dt = preint.dt_s[j]
        p_I0_Ij = v_I0 * dt - 0.5 * g_I0 * dt**2 + preint.alpha_I0[j]
        out[sel] = P_I @ preint.R_I0_Ii[j].T + p_I0_Ij
    return out
