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
from ffinit_core.init.dense_lm import LMSettings, levenberg_marquardt
from ffinit_core.init.ff_problem import DenseInformation, FFProblem, ScaleRows, poses_of
from ffinit_core.init.ff_rows import ReprojectionRows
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
        weights: np.ndarray | None = None,
    ):
        self.core = ReprojectionRows(
            points_C0, pixel, region, frame, n_regions, calib, camera, weights
        )
        self.order = self.core.order
        self.frames = self.core.frames
        ends = np.cumsum(self.core.counts)
        self.rows = [slice(int(e - c), int(e)) for c, e in zip(self.core.counts, ends, strict=True)]
        self.rows2 = [slice(2 * r.start, 2 * r.stop) for r in self.rows]
        self.n_regions = int(n_regions)
        self._cache: tuple | None = None
        # sorted inputs and the rest of the constructor's arguments, for _single
        self._inputs = (points_C0, pixel, region, frame)  # sorted on demand
        self._setup = (self.n_regions, calib, camera)
        self._subsets: dict[int, Reprojection] = {}

    def __len__(self) -> int:
        return len(self.core)

    def evaluate_all(
        self, T0: np.ndarray, Ti: np.ndarray, s_tilde: np.ndarray, jacobians: bool = False
    ) -> tuple[np.ndarray, list[np.ndarray] | None]:
        """Residuals [M,2] and, on request, Jacobians [2M,6] (pose 0), [2M,6] (own pose),
        [2M,n²] (s~) of all rows, from 4x4 pose matrices T0 = T_G_I0 and Ti [F,4,4] (T_G_Ii of
        every frame in ``frames``) and the vector s~ (init/ff_rows.py)."""
        Ti = np.asarray(Ti, float).reshape(self.frames.size, 4, 4)
        T = np.zeros((int(self.frames.max()) + 1, 4, 4))
        T[0] = T0
        T[self.frames] = Ti
        s, ds = viba.softplus_scale(s_tilde)
        at = self.core.evaluate(T[:, :3, :3], T[:, :3, 3], s)
        r = self.core.sorted_residuals(at)  # pixels, unweighted (gtsam whitens)
        return r, (self.core.full_jacobians(at, ds) if jacobians else None)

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
            idx = self.order[rows]
            self._subsets[j] = Reprojection(
                *(np.asarray(a)[idx] for a in self._inputs), *self._setup
            )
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


def smoothness_rows(n: int, weight: float) -> ScaleRows | None:
    """w (s_j - s_l) for every 4-neighbour pair of the n x n grid (None for n = 1)."""
    pairs = neighbour_pairs(n)
    if pairs.shape[0] == 0 or weight <= 0:
        return None
    return ScaleRows(n * n, pairs[:, 0], pairs[:, 1], np.zeros(pairs.shape[0]), 1.0 / weight)


def scale_prior_rows(s_start: np.ndarray, sigma: float) -> ScaleRows:
    """Optional prior s_j - s_start,j of every region."""
    s0 = np.asarray(s_start, float)
    return ScaleRows(s0.size, np.arange(s0.size), np.full(s0.size, -1), s0, sigma)


def empty_region_rows(s_start: np.ndarray, used: np.ndarray) -> ScaleRows | None:
    """Weak prior (sigma = the start value) on regions that no sample falls in: their scale
    is otherwise set only by the smoothness, and with weight 0 not at all (singular)."""
    empty = np.flatnonzero(~np.asarray(used, dtype=bool))
    if empty.size == 0:
        return None
    s0 = np.asarray(s_start, float)[empty]
    return ScaleRows(len(s_start), empty, np.full(empty.size, -1), s0, np.maximum(s0, 1e-3))


def smoothness_factor(n: int, weight: float) -> gtsam.CustomFactor | None:
    """smoothness_rows as a gtsam factor (whitened residual w (s_j - s_l))."""
    rows = smoothness_rows(n, weight)
    return None if rows is None else rows.factor(isotropic=True)


def scale_prior_factor(s_start: np.ndarray, sigma: float) -> gtsam.CustomFactor:
    """scale_prior_rows as a gtsam factor."""
    return scale_prior_rows(s_start, sigma).factor(isotropic=True)


def empty_region_prior(s_start: np.ndarray, used: np.ndarray) -> gtsam.CustomFactor | None:
    """empty_region_rows as a gtsam factor."""
    rows = empty_region_rows(s_start, used)
    return None if rows is None else rows.factor(isotropic=False)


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
    solver: str = "dense",
    on_iteration: viba.IterationHook | None = None,
) -> RefinedSolution | Failure:
    """FF VI-BA from the linear solution; Failure only when the solver cannot run.

    solver "dense" (default): init/dense_lm.py on init/ff_problem.py, gtsam's LM step for
    step; "gtsam": gtsam's LevenbergMarquardtOptimizer on the graph (the reference, ~5x
    slower, docs/refinement.md). Either way the result carries the gtsam graph and values
    (the covariance stage and gtsam.Marginals use them).
    The nl.* acceptance checks (convergence, residual, scale spread) are in refine_checks.
    on_iteration: the solver's cost per iteration (viba.solve_lm; the dense solver calls it
    the same way). The result carries the mean residual of every keyframe and region too.
    """
    if solver not in ("dense", "gtsam"):
        raise ValueError(f"refine_ff: solver must be 'dense' or 'gtsam', got {solver!r}")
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
    # the inertial factors (the dense solver's gtsam part), then the whole graph: the gauge
    # prior first (as add_inertial orders it), the inertial factors, the visual factors
    inertial = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    n_kf = viba.add_inertial(inertial, values, preint, linear, config, calib, gauge=False)
    R_p = poses_of(values, n_kf)[0][0]  # orthonormal(linear.R_G_Ii[0]), bit for bit
    p_p = np.asarray(linear.p_G_Ii[0], float)
    sigma_gauge = config.refine.prior_yaw_pos_sigma
    graph = gtsam.NonlinearFactorGraph()
    graph.add(viba.gauge_prior_factor(R_p, p_p, sigma_gauge, is_rotation=True))
    graph.push_back(inertial)
    s_tilde0 = viba.inverse_softplus_scale(s_start)
    frames = np.asarray(samples.frame, dtype=np.int64)
    sel = (frames >= 1) & (frames < n_kf)
    if not np.any(sel):
        return Failure("nl", "nl.no_samples", "no inlier samples outside keyframe 0", 0.0, 1.0)
    conf = samples.conf[sel]
    rep = Reprojection(
        samples.points_C0[sel],
        samples.pixel[sel],
        regions.index[sel],
        frames[sel],
        n_regions,
        calib,
        camera,
        weights=1.0 / (config.refine.sigma_px / np.maximum(conf, 1e-9)),  # gtsam's 1 / sigma
    )
    for factor in rep.factors(conf, config):
        graph.add(factor)
    scale_rows = []
    smooth = smoothness_rows(regions.n, config.refine.smoothness_weight)
    if smooth is not None:
        scale_rows.append(smooth)
        graph.add(smooth.factor(isotropic=True))
    if config.refine.scale_prior_sigma is not None:
        prior = scale_prior_rows(s_start, config.refine.scale_prior_sigma)
        scale_rows.append(prior)
        graph.add(prior.factor(isotropic=True))
    used = np.bincount(regions.index[frames > 0], minlength=n_regions)[:n_regions] > 0
    weak = empty_region_rows(s_start, used)
    if weak is not None:
        scale_rows.append(weak)
        graph.add(weak.factor(isotropic=False))
    information = None
    if solver == "gtsam":
        values.insert(viba.S, s_tilde0)
        try:
            outcome = viba.solve_lm(graph, values, config, on_iteration)
        except RuntimeError as exc:  # gtsam: indeterminant system, cheirality, ...
            return Failure("nl", "nl.solver", f"Levenberg-Marquardt failed: {exc}")
        vals = outcome.values
        s_tilde = vals.atVector(viba.S)
        poses = np.stack([vals.atPose3(viba.X(int(i))).matrix() for i in rep.frames])
        r = rep.evaluate_all(vals.atPose3(viba.X(0)).matrix(), poses, s_tilde)[0]
        norms = np.linalg.norm(r, axis=1)  # rows in rep.core's sorted order
    else:
        rc = config.refine
        gauge = (R_p, p_p, sigma_gauge)
        problem = FFProblem(
            inertial, n_kf, rep.core, rc.robust_loss, rc.robust_k, gauge, scale_rows
        )
        settings = LMSettings(rel_tol=rc.lm_rel_tol, max_iterations=rc.lm_max_iterations)
        hook = None if on_iteration is None else viba.lm_iteration_hook(on_iteration)
        try:
            res = levenberg_marquardt(
                problem, problem.initial_state(values, s_tilde0), settings, hook
            )
        except RuntimeError as exc:  # gtsam: cheirality, ...
            return Failure("nl", "nl.solver", f"Levenberg-Marquardt failed: {exc}")
        state = res.state
        vals = state.values
        s_tilde = state.s_tilde
        vals.insert(viba.S, s_tilde)
        outcome = viba.LMOutcome(
            vals, res.iterations, res.iterations < rc.lm_max_iterations, res.error
        )
        norms = problem.residual_norms(state)  # rows in rep.core's sorted order
        information = DenseInformation(graph, vals, problem, state)
    mean_px = float(np.mean(norms))
    scales = viba.softplus_scale(s_tilde)[0]
    if not (np.isfinite(mean_px) and np.all(np.isfinite(scales))):
        return Failure("nl", "nl.not_converged", "the refinement diverged (non-finite state)")
    per_frame = viba.group_means(norms, rep.core.row_frame, n_kf)
    per_region = viba.group_means(norms, rep.core.row_region, n_regions)
    out = viba.refined_solution(
        "ff", outcome, n_kf, scales, mean_px, graph, config.gravity, per_frame, per_region
    )
    out.information = information
    return out
