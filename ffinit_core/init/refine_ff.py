"""Feature-free VI-BA with regional scales (paper Eq. reproj_feature_free, supp. §VII-C).

Unknowns: keyframe states X(i), V(i), B(i) and the regional scales s~ (one gtsam Vector).
Each RANSAC-inlier sample k of frame i is the predicted point p̄_k (C0, up to scale) seen at
the measured model-grid pixel z_k. With s = eps + softplus(s~_region(k)):

    p_I0 = s R_I_C p̄_k + p_I_C               (the point in I0)
    p_G  = R_G_I0 p_I0 + p_G_I0              (through the optimized keyframe-0 pose)
    p_Ii = R_G_Ii^T (p_G - p_G_Ii)
    p_C  = R_I_C^T (p_Ii - p_I_C)
    r_k  = K π(p_C) - z_k                    (pixels; information conf² / σ_px²)

All samples of one frame form ONE gtsam.CustomFactor (keys X(0), X(i), S) with analytic,
vectorized Jacobians: one factor per point is 20-40x slower (DESIGN.md §5). Neighbouring
regions are tied by the smoothness residual w (s_j - s_l), w = config.smoothness_weight.
"""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np

from ffinit_core.init import viba
from ffinit_core.init.config import InitConfig
from ffinit_core.init.records import (
    Failure,
    LinearSolution,
    Preintegration,
    RefinedSolution,
    Regions,
    Samples,
    Window,
)
from ffinit_core.init.regions import neighbour_pairs
from ffinit_core.types import Calibration


class FrameReprojection:
    """The reprojection residuals of all samples of one frame and their Jacobians.

    Kept as a plain object (not only a closure) so tests can evaluate it directly.
    """

    def __init__(
        self,
        points_C0: np.ndarray,
        pixel: np.ndarray,
        region: np.ndarray,
        n_regions: int,
        calib: Calibration,
        camera: Any,
    ):
        self.q = np.asarray(points_C0, float) @ calib.R_I_C.T  # R_I_C p̄, [M,3]
        self.z = np.asarray(pixel, float)
        self.region = np.asarray(region, dtype=np.int64)
        self.n_regions = int(n_regions)
        self.R_I_C = np.asarray(calib.R_I_C, float)
        self.p_I_C = np.asarray(calib.p_I_C, float)
        self.f = np.array([camera.fx, camera.fy], float)
        self.c = np.array([camera.cx, camera.cy], float)
        self._rows = np.arange(self.q.shape[0])

    def evaluate(
        self,
        T_G_I0: gtsam.Pose3,
        T_G_Ii: gtsam.Pose3,
        s_tilde: np.ndarray,
        jacobians: bool = False,
    ) -> tuple[np.ndarray, list[np.ndarray] | None]:
        """Residuals [M,2] (pixels) and, on request, Jacobians [2M,6], [2M,6], [2M,n²]."""
        R0, p0 = T_G_I0.rotation().matrix(), T_G_I0.translation()
        Ri, pi = T_G_Ii.rotation().matrix(), T_G_Ii.translation()
        s, ds = viba.softplus_scale(s_tilde)
        s_k = s[self.region]
        p_I0 = s_k[:, None] * self.q + self.p_I_C
        # p_Ii = Ri^T (R0 p_I0 + p0 - pi); p_C = R_C_I (p_Ii - p_I_C), row-vector form.
        R_Ii_I0 = Ri.T @ R0
        p_Ii = p_I0 @ R_Ii_I0.T + Ri.T @ (p0 - pi)
        p_C = (p_Ii - self.p_I_C) @ self.R_I_C
        inv_z = 1.0 / p_C[:, 2]
        xy = p_C[:, :2] * inv_z[:, None]
        r = self.f * xy + self.c - self.z
        if not jacobians:
            return r, None
        m = r.shape[0]
        M1 = self.R_I_C.T  # d p_C / d p_Ii
        M0 = M1 @ R_Ii_I0  # d p_C / d p_I0
        # D [m,3,13] = d p_C / d [omega_0, v_0, omega_i, v_i, s] (tangents: T Exp(xi)):
        # p_G moves by R0 (omega_0 x p_I0 + v_0); p_Ii then by -(omega_i x p_Ii) - v_i.
        D = np.empty((m, 3, 13))
        D[:, :, 0:3] = -(M0 @ viba.skew(p_I0))
        D[:, :, 3:6] = M0
        D[:, :, 6:9] = M1 @ viba.skew(p_Ii)
        D[:, :, 9:12] = -M1
        D[:, :, 12] = (self.q @ M0.T) * ds[self.region][:, None]
        Jp = np.zeros((m, 2, 3))  # d pixel / d p_C
        Jp[:, 0, 0] = self.f[0] * inv_z
        Jp[:, 1, 1] = self.f[1] * inv_z
        Jp[:, :, 2] = -(self.f * xy) * inv_z[:, None]
        J = Jp @ D  # one batched product for all blocks
        JS = np.zeros((m, 2, self.n_regions))
        JS[self._rows, :, self.region] = J[:, :, 12]
        return r, [
            J[:, :, 0:6].reshape(2 * m, 6),
            J[:, :, 6:12].reshape(2 * m, 6),
            JS.reshape(2 * m, -1),
        ]

    def factor(self, frame: int, conf: np.ndarray, config: InitConfig) -> gtsam.CustomFactor:
        sigmas = np.repeat(config.sigma_px / np.maximum(np.asarray(conf, float), 1e-9), 2)
        noise = viba.robust_model(gtsam.noiseModel.Diagonal.Sigmas(sigmas), config)

        def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
            k0, ki, ks = this.keys()
            r, J = self.evaluate(
                values.atPose3(k0), values.atPose3(ki), values.atVector(ks), H is not None
            )
            if H is not None:
                H[0], H[1], H[2] = J
            return r.reshape(-1)

        return gtsam.CustomFactor(noise, [viba.X(0), viba.X(frame), viba.S], error)


def smoothness_factor(n: int, weight: float) -> gtsam.CustomFactor | None:
    """w (s_j - s_l) for every 4-neighbour pair of the n x n grid (None for n = 1)."""
    pairs = neighbour_pairs(n)
    if pairs.shape[0] == 0 or weight <= 0:
        return None
    rows = np.arange(pairs.shape[0])

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        s, ds = viba.softplus_scale(values.atVector(this.keys()[0]))
        if H is not None:
            J = np.zeros((pairs.shape[0], n * n))
            J[rows, pairs[:, 0]] = ds[pairs[:, 0]]
            J[rows, pairs[:, 1]] = -ds[pairs[:, 1]]
            H[0] = J
        return s[pairs[:, 0]] - s[pairs[:, 1]]

    noise = gtsam.noiseModel.Isotropic.Sigma(pairs.shape[0], 1.0 / weight)
    return gtsam.CustomFactor(noise, [viba.S], error)


def scale_prior_factor(s_start: np.ndarray, sigma: float) -> gtsam.CustomFactor:
    """Optional prior s_j - s_start,j of every region."""
    s0 = np.asarray(s_start, float)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        s, ds = viba.softplus_scale(values.atVector(this.keys()[0]))
        if H is not None:
            H[0] = np.diag(ds)
        return s - s0

    return gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(s0.size, sigma), [viba.S], error)


def empty_region_prior(s_start: np.ndarray, used: np.ndarray) -> gtsam.CustomFactor | None:
    """Weak prior (sigma = the start value) on regions that no sample falls in: their scale
    is otherwise set only by the smoothness, and with weight 0 not at all (singular)."""
    empty = np.flatnonzero(~np.asarray(used, dtype=bool))
    if empty.size == 0:
        return None
    s0 = np.asarray(s_start, float)[empty]
    n = len(s_start)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        s, ds = viba.softplus_scale(values.atVector(this.keys()[0]))
        if H is not None:
            J = np.zeros((empty.size, n))
            J[np.arange(empty.size), empty] = ds[empty]
            H[0] = J
        return s[empty] - s0

    noise = gtsam.noiseModel.Diagonal.Sigmas(np.maximum(s0, 1e-3))
    return gtsam.CustomFactor(noise, [viba.S], error)


def initial_scales(linear: LinearSolution, n_regions: int, config: InitConfig) -> np.ndarray:
    """Start of every regional scale: the linear scale, or the authors' constant start."""
    value = config.scale_init_value if config.scale_init == "constant" else linear.scale
    return np.full(n_regions, float(value))


def refine_ff(
    window: Window,
    preint: Preintegration,
    samples: Samples,
    linear: LinearSolution,
    regions: Regions,
    config: InitConfig,
    calib: Calibration,
    camera: Any,
) -> RefinedSolution | Failure:
    """FF VI-BA from the linear solution; Failure only when the solver cannot run.

    The nl.* acceptance checks (convergence, residual, scale spread) are in refine_checks.
    """
    n_regions = regions.n * regions.n
    s_start = initial_scales(linear, n_regions, config)
    if not np.all(np.isfinite(s_start)) or np.any(s_start <= viba.SCALE_EPS):
        return Failure(
            "nl",
            "nl.bad_start",
            f"start scale {s_start[0]:.3g} is not above {viba.SCALE_EPS:g}",
            float(s_start[0]),
            viba.SCALE_EPS,
        )
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    n_kf = viba.add_inertial(graph, values, preint, linear, config, calib)
    values.insert(viba.S, viba.inverse_softplus_scale(s_start))
    frames = np.asarray(samples.frame, dtype=np.int64)
    per_frame: list[tuple[int, FrameReprojection]] = []
    for i in range(1, n_kf):
        sel = frames == i
        if not np.any(sel):
            continue
        rep = FrameReprojection(
            samples.points_C0[sel], samples.pixel[sel], regions.index[sel], n_regions, calib, camera
        )
        graph.add(rep.factor(i, samples.conf[sel], config))
        per_frame.append((i, rep))
    if not per_frame:
        return Failure("nl", "nl.no_samples", "no inlier samples outside keyframe 0", 0.0, 1.0)
    smooth = smoothness_factor(regions.n, config.smoothness_weight)
    if smooth is not None:
        graph.add(smooth)
    if config.scale_prior_sigma is not None:
        graph.add(scale_prior_factor(s_start, config.scale_prior_sigma))
    used = np.bincount(regions.index[frames > 0], minlength=n_regions)[:n_regions] > 0
    weak = empty_region_prior(s_start, used)
    if weak is not None:
        graph.add(weak)
    try:
        outcome = viba.solve_lm(graph, values, config)
    except RuntimeError as exc:  # gtsam: indeterminant system, cheirality, ...
        return Failure("nl", "nl.solver", f"Levenberg-Marquardt failed: {exc}")
    vals = outcome.values
    s_tilde = vals.atVector(viba.S)
    norms = [
        np.linalg.norm(
            rep.evaluate(vals.atPose3(viba.X(0)), vals.atPose3(viba.X(i)), s_tilde)[0], axis=1
        )
        for i, rep in per_frame
    ]
    mean_px = float(np.mean(np.concatenate(norms)))
    scales = viba.softplus_scale(s_tilde)[0]
    if not (np.isfinite(mean_px) and np.all(np.isfinite(scales))):
        return Failure("nl", "nl.not_converged", "the refinement diverged (non-finite state)")
    return viba.refined_solution("ff", outcome, n_kf, scales, mean_px, graph, config.gravity)
