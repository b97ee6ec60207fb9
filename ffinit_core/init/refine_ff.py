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
regions are tied by the smoothness residual w (s_j - s_l), w = config.refine.smoothness_weight.
"""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np

from ffinit_core.init import viba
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
from ffinit_core.options import InitConfig
from ffinit_core.types import Calibration


class Reprojection:
    """The reprojection residuals of the samples of several frames and their Jacobians.

    One vectorized evaluation serves all frames: gtsam still sees one CustomFactor per frame
    (keys X(0), X(i), S; see factors()), but these factors share this object, and the first
    of them called at some values computes every frame at once and keeps the result; the
    others find their rows there when their own inputs (pose 0, pose i, s~) are the very
    same bits. gtsam calls the factors of a graph one after the other at the same values
    (linearize, error), so a window costs one numpy evaluation per call instead of one per
    frame (numpy's per-call overhead dominates at ~100 samples per frame).

    Rows are grouped by frame (frames in increasing order, samples of a frame in their
    given order); ``rows[j]`` is the slice of frame ``frames[j]``.
    """

    def __init__(
        self,
        points_C0: np.ndarray,
        pixel: np.ndarray,
        region: np.ndarray,
        frame: np.ndarray,
        n_regions: int,
        calib: Calibration,
        camera: Any,
    ):
        frame = np.asarray(frame, dtype=np.int64).reshape(-1)
        order = np.argsort(frame, kind="stable")
        self.order = order
        self.frames = np.unique(frame)
        counts = np.bincount(np.searchsorted(self.frames, frame), minlength=self.frames.size)
        ends = np.cumsum(counts)
        self.rows = [slice(int(e - c), int(e)) for c, e in zip(counts, ends, strict=True)]
        self.rows2 = [slice(2 * r.start, 2 * r.stop) for r in self.rows]
        self.R_I_C = np.asarray(calib.R_I_C, float)
        self.R_C_I = np.ascontiguousarray(self.R_I_C.T)
        self.p_I_C = np.asarray(calib.p_I_C, float)
        self.q = np.asarray(points_C0, float)[order] @ self.R_I_C.T  # R_I_C p̄, [M,3]
        self.z = np.asarray(pixel, float)[order]
        self.region = np.asarray(region, dtype=np.int64)[order]
        self.n_regions = int(n_regions)
        self.f = np.array([camera.fx, camera.fy], float)
        self.c = np.array([camera.cx, camera.cy], float)
        m = self.q.shape[0]
        self._c_minus_z = self.c - self.z  # [M,2]
        self._counts = counts
        self._rows = np.arange(m)
        self._cache: tuple | None = None
        # sorted inputs and the rest of the constructor's arguments, for _single
        self._inputs = (np.asarray(points_C0, float)[order], self.z, self.region, frame[order])
        self._setup = (self.n_regions, calib, camera)
        self._subsets: dict[int, Reprojection] = {}

    def __len__(self) -> int:
        return int(self.q.shape[0])

    def evaluate_all(
        self, T0: np.ndarray, Ti: np.ndarray, s_tilde: np.ndarray, jacobians: bool = False
    ) -> tuple[np.ndarray, list[np.ndarray] | None]:
        """Residuals [M,2] and, on request, Jacobians [2M,6] (pose 0), [2M,6] (own pose),
        [2M,n²] (s~) of all rows, from 4x4 pose matrices T0 = T_G_I0 and Ti [F,4,4] (T_G_Ii of
        every frame in ``frames``) and the vector s~."""
        F = self.frames.size
        Ti = np.asarray(Ti, float).reshape(F, 4, 4)
        R0, p0 = T0[:3, :3], T0[:3, 3]
        RiT = Ti[:, :3, :3].transpose(0, 2, 1)  # R_Ii_G
        s, ds = viba.softplus_scale(s_tilde)
        s_k = s[self.region]
        # p_Ii = R_Ii_I0 p_I0 + d with d = Ri^T (p0 - pi); p_C = R_C_I (p_Ii - p_I_C) and
        # p_I0 = s_k q + p_I_C give p_C = s_k M0 q + t (M0 = R_C_I R_Ii_I0).
        R = RiT @ R0  # R_Ii_I0 [F,3,3]
        d = np.einsum("fij,fj->fi", RiT, p0 - Ti[:, :3, 3])
        M0 = self.R_C_I @ R
        t = (R @ self.p_I_C + d - self.p_I_C) @ self.R_I_C  # R_C_I (...), [F,3]
        qc = np.empty_like(self.q)  # M0 q of every row, with its own frame's M0
        for j, rows in enumerate(self.rows):
            np.matmul(self.q[rows], M0[j].T, out=qc[rows])
        p_C = s_k[:, None] * qc + (t[0] if F == 1 else np.repeat(t, self._counts, axis=0))
        inv_z = 1.0 / p_C[:, 2]
        x = p_C[:, 0] * inv_z
        y = p_C[:, 1] * inv_z
        r = np.empty((x.shape[0], 2))
        r[:, 0] = self.f[0] * x + self._c_minus_z[:, 0]
        r[:, 1] = self.f[1] * y + self._c_minus_z[:, 1]
        if not jacobians:
            return r, None
        m = r.shape[0]
        # d pixel / d p_C = diag(f) / z [[1, 0, -x], [0, 1, -y]]; G = d pixel / d p_Ii
        # = (d pixel / d p_C) R_C_I, [m,2,3].
        fz0 = self.f[0] * inv_z
        fz1 = self.f[1] * inv_z
        M1 = self.R_C_I
        G = np.empty((m, 2, 3))
        G[:, 0, :] = fz0[:, None] * (M1[0] - x[:, None] * M1[2])
        G[:, 1, :] = fz1[:, None] * (M1[1] - y[:, None] * M1[2])
        # Tangents T Exp(xi): p_Ii moves by -(omega_i x p_Ii) - v_i, so with a [b]x = (a x b)^T
        # for a row a: d/d omega_i = G x p_Ii, d/d v_i = -G. p_G moves by R0 (omega_0 x p_I0 +
        # v_0), p_Ii by R_Ii_I0 (...): d/d v_0 = G R_Ii_I0 and, as R_Ii_I0 p_I0 = p_Ii - d
        # and R [p]x = [R p]x R, d/d omega_0 = (G [d]x - G x p_Ii) R_Ii_I0.
        p_Ii = (p_C @ M1) + self.p_I_C  # R_I_C p_C + p_I_C
        P0, P1, P2 = p_Ii[:, None, 0], p_Ii[:, None, 1], p_Ii[:, None, 2]
        G0, G1, G2 = G[:, :, 0], G[:, :, 1], G[:, :, 2]
        C = np.empty((m, 2, 3))  # G x p_Ii
        C[:, :, 0] = G1 * P2 - G2 * P1
        C[:, :, 1] = G2 * P0 - G0 * P2
        C[:, :, 2] = G0 * P1 - G1 * P0
        Gf, Cf = G.reshape(2 * m, 3), C.reshape(2 * m, 3)
        H0 = np.empty((2 * m, 6))
        for j, rr in enumerate(self.rows2):
            H0[rr, 0:3] = (Gf[rr] @ viba.skew(d[j]) - Cf[rr]) @ R[j]
            np.matmul(Gf[rr], R[j], out=H0[rr, 3:6])
        Hi = np.empty((2 * m, 6))
        Hi[:, 0:3] = Cf
        np.negative(Gf, out=Hi[:, 3:6])
        # d p_C / d s~ = M0 q ds: d pixel / d s~ from the rows of d pixel / d p_C.
        dsk = ds[self.region]
        HS = np.zeros((m, 2, self.n_regions))
        HS[self._rows, 0, self.region] = fz0 * (qc[:, 0] - x * qc[:, 2]) * dsk
        HS[self._rows, 1, self.region] = fz1 * (qc[:, 1] - y * qc[:, 2]) * dsk
        return r, [H0, Hi, HS.reshape(2 * m, self.n_regions)]

    def _frame_result(
        self, values: gtsam.Values, keys: list[int], j: int, jacobians: bool
    ) -> tuple[np.ndarray, list[np.ndarray] | None] | None:
        """Rows of frame slot j at values (pose keys[0] = X(0), keys[1 + f] = frame f, S)."""
        T0 = values.atPose3(keys[0]).matrix()
        Tj = values.atPose3(keys[1 + j]).matrix()
        st = values.atVector(keys[-1])
        tag = (T0.tobytes(), st.tobytes())
        cached = self._cache  # one tuple, replaced as a whole
        if (
            cached is None
            or cached[0] != tag
            or cached[1][j] != Tj.tobytes()
            or (jacobians and cached[3] is None)
        ):
            if not all(values.exists(k) for k in keys[1:-1]):
                return None  # only this factor's keys: see _single
            Ts = [Tj if f == j else values.atPose3(k).matrix() for f, k in enumerate(keys[1:-1])]
            r, J = self.evaluate_all(T0, np.stack(Ts), st, jacobians)
            cached = (tag, [T.tobytes() for T in Ts], r, J)
            self._cache = cached
        r, J = cached[2][self.rows[j]], cached[3]
        if not jacobians:
            return r, None
        rr = self.rows2[j]
        return r, [J[0][rr], J[1][rr], J[2][rr]]

    def factors(self, conf: np.ndarray, config: InitConfig) -> list[gtsam.CustomFactor]:
        """One CustomFactor per frame (keys X(0), X(i), S), information conf² / σ_px² per
        row and the configured robust loss; conf [M] in the order the samples were given."""
        conf = np.asarray(conf, float)[self.order]
        keys = [viba.X(0)] + [viba.X(int(i)) for i in self.frames] + [viba.S]
        out = []
        for j, rows in enumerate(self.rows):
            sigmas = np.repeat(config.refine.sigma_px / np.maximum(conf[rows], 1e-9), 2)
            noise = viba.robust_model(gtsam.noiseModel.Diagonal.Sigmas(sigmas), config)

            def error(this, values, H, j=j) -> np.ndarray:
                out = self._frame_result(values, keys, j, H is not None)
                if out is None:
                    return self._single(this, values, H, j)
                r, J = out
                if H is not None:
                    H[0], H[1], H[2] = J
                return r.reshape(-1)

            out.append(gtsam.CustomFactor(noise, [keys[0], keys[1 + j], keys[-1]], error))
        return out

    def _single(self, this, values, H, j) -> np.ndarray:
        """Frame slot j alone, for values holding only this factor's keys."""
        if j not in self._subsets:
            rows = self.rows[j]
            self._subsets[j] = Reprojection(*(a[rows] for a in self._inputs), *self._setup)
        k0, ki, ks = this.keys()
        T0, Ti = values.atPose3(k0).matrix(), values.atPose3(ki).matrix()
        r, J = self._subsets[j].evaluate_all(T0, Ti[None], values.atVector(ks), H is not None)
        if H is not None:
            H[0], H[1], H[2] = J
        return r.reshape(-1)


class FrameReprojection(Reprojection):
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
        m = np.asarray(points_C0).shape[0]
        super().__init__(points_C0, pixel, region, np.ones(m, np.int64), n_regions, calib, camera)

    def evaluate(
        self,
        T_G_I0: gtsam.Pose3,
        T_G_Ii: gtsam.Pose3,
        s_tilde: np.ndarray,
        jacobians: bool = False,
    ) -> tuple[np.ndarray, list[np.ndarray] | None]:
        """Residuals [M,2] (pixels) and, on request, Jacobians [2M,6], [2M,6], [2M,n²]."""
        return self.evaluate_all(
            T_G_I0.matrix(), T_G_Ii.matrix()[None], np.asarray(s_tilde, float), jacobians
        )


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
    value = (
        config.refine.scale_init_value if config.refine.scale_init == "constant" else linear.scale
    )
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
    on_iteration: viba.IterationHook | None = None,
) -> RefinedSolution | Failure:
    """FF VI-BA from the linear solution; Failure only when the solver cannot run.

    The nl.* acceptance checks (convergence, residual, scale spread) are in refine_checks.
    on_iteration: the solver's cost per iteration (viba.solve_lm).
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
    sel = (frames >= 1) & (frames < n_kf)
    if not np.any(sel):
        return Failure("nl", "nl.no_samples", "no inlier samples outside keyframe 0", 0.0, 1.0)
    rep = Reprojection(
        samples.points_C0[sel],
        samples.pixel[sel],
        regions.index[sel],
        frames[sel],
        n_regions,
        calib,
        camera,
    )
    for factor in rep.factors(samples.conf[sel], config):
        graph.add(factor)
    smooth = smoothness_factor(regions.n, config.refine.smoothness_weight)
    if smooth is not None:
        graph.add(smooth)
    if config.refine.scale_prior_sigma is not None:
        graph.add(scale_prior_factor(s_start, config.refine.scale_prior_sigma))
    used = np.bincount(regions.index[frames > 0], minlength=n_regions)[:n_regions] > 0
    weak = empty_region_prior(s_start, used)
    if weak is not None:
        graph.add(weak)
    try:
        outcome = viba.solve_lm(graph, values, config, on_iteration)
    except RuntimeError as exc:  # gtsam: indeterminant system, cheirality, ...
        return Failure("nl", "nl.solver", f"Levenberg-Marquardt failed: {exc}")
    vals = outcome.values
    s_tilde = vals.atVector(viba.S)
    poses = np.stack([vals.atPose3(viba.X(int(i))).matrix() for i in rep.frames])
    r = rep.evaluate_all(vals.atPose3(viba.X(0)).matrix(), poses, s_tilde)[0]
    norms = np.linalg.norm(r, axis=1)  # rows in rep's order: by frame, then given order
    mean_px = float(np.mean(norms))
    scales = viba.softplus_scale(s_tilde)[0]
    if not (np.isfinite(mean_px) and np.all(np.isfinite(scales))):
        return Failure("nl", "nl.not_converged", "the refinement diverged (non-finite state)")
    per_frame = viba.group_means(
        norms, np.repeat(rep.frames, [r.stop - r.start for r in rep.rows]), n_kf
    )
    per_region = viba.group_means(norms, rep.region, n_regions)
    return viba.refined_solution(
        "ff", outcome, n_kf, scales, mean_px, graph, config.gravity, per_frame, per_region
    )
