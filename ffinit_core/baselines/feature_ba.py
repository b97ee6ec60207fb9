"""The feature VI-BA of the baselines (paper Eq. nonlinear_system_feature), with optional
depth factors (Dep.(AB), Dep.(Const.)).

States as every VI-BA here (init/viba.py): per pose X(i) = T_G_Ii, V(i), B(i), the prior on
pose 0's yaw and position and the biases, IMU factors between consecutive poses. Landmarks
L(t) in G, one reprojection factor per observation of the normalized coordinates (x/z, y/z)
with sigma = sigma_px / s, s the local pixels per normalized unit of the tracker's camera at
that observation (``pixel_scale``: the focal length for a pinhole, less towards a fisheye's
rim), so ``sigma_px`` and the robust loss are in pixels of the tracker's images (raw pixels
when it tracks the raw frames, as OpenVINS), with the per-row robust loss.

Depth factors (optional, one vectorized factor per keyframe i over its observations t, with
the keyframe's parameters D(i) = [log a_i] or [log a_i, b_i]):

    r_ti = log z_Ci(L_t) - log(a_i d_ti + b_i),   sigma = depth_sigma (relative depth),

z_Ci the landmark's depth in camera i, d_ti the model's depth of the observation. The log
makes the residual relative (a depth error of 5 % weighs the same near and far) and keeps
a_i > 0. One round of outlier rejection as the project's other VI-BA (init/landmarks.py):
tracks with an observation beyond OUTLIER_SIGMAS sigma_px are dropped and the problem solved
again from the first solution.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np

from ffinit_core.baselines.feature_problem import FeatureInformation, FeatureProblem
from ffinit_core.init import checks, viba
from ffinit_core.init.dense_lm import LMSettings, levenberg_marquardt
from ffinit_core.init.ff_problem import poses_of
from ffinit_core.init.landmarks import outlier_tracks
from ffinit_core.init.records import Failure, Preintegration, RefinedSolution
from ffinit_core.options import InitConfig
from ffinit_core.types import Calibration


def D(i: int) -> int:
    """Key of keyframe i's depth parameters."""
    return gtsam.symbol("d", i)


@dataclass
class DepthFactors:
    """depth [T,N]: the model's depth of every observation (NaN: none); start [N,2] the start
    [log a_i, b_i] of every keyframe; shift: estimate b_i (Dep.(AB)) or keep b_i = 0."""

    depth: np.ndarray
    start: np.ndarray
    shift: bool


@dataclass
class FeatureBA:
    """The refined solution and what the baselines report beside it: the landmarks [T,3]
    (NaN for rejected tracks), the tracks kept [T], and the refined depth parameters
    (a [N], b [N], NaN for keyframes without depth factors) when there were depth factors."""

    refined: RefinedSolution
    landmarks_G: np.ndarray
    kept: np.ndarray
    a: np.ndarray | None = None
    b: np.ndarray | None = None


def _depth_factor(i: int, tracks: np.ndarray, d: np.ndarray, shift: bool, calib, config):
    """Keys [X(i), D(i), L(t) for t in tracks]; residuals [m] (module doc)."""
    R_C_I = calib.R_I_C.T
    p_I_C = np.asarray(calib.p_I_C, float)
    ez = R_C_I[2]
    m = tracks.size

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        keys = this.keys()
        T = values.atPose3(keys[0])
        prm = values.atVector(keys[1])
        R, p = T.rotation().matrix(), T.translation()
        Lm = np.stack([values.atPoint3(k) for k in keys[2:]])
        P_I = (Lm - p) @ R  # R^T (L - p)
        z = (P_I - p_I_C) @ ez
        a = float(np.exp(prm[0]))
        b = float(prm[1]) if shift else 0.0
        model = a * d + b
        good = (z > 1e-6) & (model > 1e-6)
        r = np.where(good, np.log(np.where(good, z, 1.0)) - np.log(np.where(good, model, 1.0)),
                     0.0)  # fmt: skip
        if H is not None:
            gz = np.where(good, 1.0 / np.where(good, z, 1.0), 0.0)[:, None] * ez[None]  # dr/dP_I
            J_pose = np.zeros((m, 6))
            J_pose[:, :3] = np.einsum("mj,mjk->mk", gz, viba.skew(P_I))  # P_I' = P_I + [P_I]x w
            J_pose[:, 3:] = -gz  # P_I' = P_I - v
            H[0] = J_pose
            J_d = np.zeros((m, prm.size))
            J_d[:, 0] = np.where(good, -(a * d) / np.where(good, model, 1.0), 0.0)
            if shift:
                J_d[:, 1] = np.where(good, -1.0 / np.where(good, model, 1.0), 0.0)
            H[1] = J_d
            J_L = gz @ R.T  # dr/dL, one row per landmark
            for k in range(m):
                block = np.zeros((m, 3))
                block[k] = J_L[k]
                H[2 + k] = block
        return r

    keys = [viba.X(i), D(i)] + [viba.L(int(t)) for t in tracks]
    base = gtsam.noiseModel.Isotropic.Sigma(m, config.baselines.depth_sigma)
    return gtsam.CustomFactor(viba.robust_model(base, config), keys, error)


def pixel_scale(camera: Any, uv: np.ndarray, h: float = 1e-4) -> np.ndarray:
    """Pixels per normalized unit [...] at observations uv [...,2] of ``camera``: the
    geometric mean of the singular values of d(pixel)/d(uv), by central differences (NaN
    where the camera cannot image the ray)."""
    flat = np.asarray(uv, float).reshape(-1, 2)
    out = np.full(flat.shape[0], np.nan)
    ok = np.all(np.isfinite(flat), axis=1)
    if np.any(ok):
        x = flat[ok]
        cols = []
        for k in range(2):
            e = np.zeros(2)
            e[k] = h
            hi = camera.project(np.c_[x + e, np.ones(len(x))])
            lo = camera.project(np.c_[x - e, np.ones(len(x))])
            cols.append((hi - lo) / (2 * h))
        J = np.stack(cols, axis=-1)  # [M,2,2]
        out[ok] = np.sqrt(np.abs(np.linalg.det(J)))
    return out.reshape(np.shape(uv)[:-1])


def _build(uv, valid, preint, start, L_start, calib, config, scale_px, depth, previous):
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    n_kf = viba.add_inertial(graph, values, preint, start, config, calib)
    if previous is not None:
        for i in range(n_kf):
            values.update(viba.X(i), previous.atPose3(viba.X(i)))
            values.update(viba.V(i), previous.atVector(viba.V(i)))
            values.update(viba.B(i), previous.atConstantBias(viba.B(i)))
    tracks = np.flatnonzero(valid.any(axis=1))
    for t in tracks:
        start_t = L_start[t] if previous is None else previous.atPoint3(viba.L(int(t)))
        values.insert(viba.L(int(t)), np.asarray(start_t, float))
    if depth is not None:
        k = 2 if depth.shift else 1
        has = valid & np.isfinite(depth.depth)
        for i in range(n_kf):
            if has[:, i].any():
                prm = depth.start[i, :k] if previous is None else previous.atVector(D(i))
                values.insert(D(i), np.asarray(prm, float))
    _add_visual(graph, uv, valid, calib, config, scale_px, depth, n_kf)
    return graph, values, n_kf


def _add_visual(graph, uv, valid, calib, config, scale_px, depth, n_kf) -> None:
    """The projection factors of the observations in valid and the depth factors."""
    K = gtsam.Cal3_S2(1.0, 1.0, 0.0, 0.0, 0.0)  # normalized coordinates
    body_P_cam = gtsam.Pose3(gtsam.Rot3(viba.orthonormal(calib.R_I_C)), calib.p_I_C)
    for t in np.flatnonzero(valid.any(axis=1)):
        for i in np.flatnonzero(valid[t]):
            sigma = config.refine.sigma_px / float(scale_px[t, i])
            noise = viba.robust_model(gtsam.noiseModel.Isotropic.Sigma(2, sigma), config)
            graph.add(gtsam.GenericProjectionFactorCal3_S2(
                uv[t, i], noise, viba.X(int(i)), viba.L(int(t)), K, False, False,
                body_P_cam))  # fmt: skip
    if depth is not None:
        has = valid & np.isfinite(depth.depth)
        for i in range(n_kf):
            ts = np.flatnonzero(has[:, i])
            if ts.size:
                graph.add(_depth_factor(i, ts, depth.depth[ts, i], depth.shift, calib, config))


def observation_errors(values: gtsam.Values, uv, valid, calib) -> np.ndarray:
    """|reprojection - observation| [T,N] in normalized units (NaN where not observed)."""
    T, N = valid.shape
    err = np.full((T, N), np.nan)
    present = np.array([values.exists(viba.L(int(t))) for t in range(T)], dtype=bool)
    for i in range(N):
        m = valid[:, i] & present
        if not np.any(m):
            continue
        pose = values.atPose3(viba.X(i))
        R, p = pose.rotation().matrix(), pose.translation()
        Lm = np.stack([values.atPoint3(viba.L(int(t))) for t in np.flatnonzero(m)])
        P_C = ((Lm - p) @ R - calib.p_I_C) @ calib.R_I_C
        with np.errstate(divide="ignore", invalid="ignore"):
            q = P_C[:, :2] / P_C[:, 2:]
        e = np.linalg.norm(q - uv[m, i], axis=1)
        err[m, i] = np.where(P_C[:, 2] > 0, e, np.inf)
    return err


def _inertial(preint, start, config, calib):
    """add_inertial's factors without the gauge prior, the start values, keyframes and the
    gauge prior's (R_p, p_p, sigma): shared by both rounds and the result's graph."""
    inertial = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    n_kf = viba.add_inertial(inertial, values, preint, start, config, calib, gauge=False)
    R_p = poses_of(values, n_kf)[0][0]  # orthonormal(start.R_G_Ii[0]), as the gauge prior
    gauge = (R_p, np.asarray(start.p_G_Ii[0], float), config.refine.prior_yaw_pos_sigma)
    return inertial, values, n_kf, gauge


def _dense_round(uv, valid, inertial, L_start, calib, config, scale_px, depth, previous,
                 on_iteration):  # fmt: skip
    """One round of the VI-BA by the dense solver (baselines/feature_problem.py) on the
    observations in valid: (problem, solved state, LM result, tracks [T'] of its
    landmarks). inertial: _inertial's; previous: the (problem, state, tracks) of the round
    before (its solution is the start)."""
    inertial, values, n_kf, gauge = inertial
    tracks = np.flatnonzero(valid.any(axis=1))
    landmark = np.full(valid.shape[0], -1, np.int64)
    landmark[tracks] = np.arange(tracks.size)
    obs_t, obs_i = np.nonzero(valid[tracks])
    sigma = config.refine.sigma_px / scale_px[tracks[obs_t], obs_i]
    dep, prm = None, np.zeros((n_kf, 2))
    if depth is not None:
        k = 2 if depth.shift else 1
        has = valid & np.isfinite(depth.depth)
        has_prm = has.any(axis=0)
        d_t, d_i = np.nonzero(has[tracks])
        dep = (d_t, d_i, depth.depth[tracks[d_t], d_i], depth.shift,
               config.baselines.depth_sigma, has_prm)  # fmt: skip
        prm[:, :k] = depth.start[:, :k]
    L0 = np.asarray(L_start, float)[tracks]
    if previous is not None:
        _, before, before_tracks = previous
        values = gtsam.Values(before.values)
        L0 = before.L[np.searchsorted(before_tracks, tracks)]
        prm = before.prm.copy()
    rc = config.refine
    obs_uv = uv[tracks[obs_t], obs_i]
    problem = FeatureProblem(inertial, n_kf, gauge, obs_t, obs_i, obs_uv, sigma, calib,
                             rc.robust_loss, rc.robust_k, tracks.size, dep)  # fmt: skip
    settings = LMSettings(rel_tol=rc.lm_rel_tol, max_iterations=rc.lm_max_iterations)
    hook = None if on_iteration is None else viba.lm_iteration_hook(on_iteration)
    res = levenberg_marquardt(problem, problem.initial_state(values, L0, prm), settings, hook)
    return problem, res.state, res, tracks


def _dense_errors(problem, state, tracks, shape) -> np.ndarray:
    """observation_errors [T, N] of a dense round (NaN where not observed)."""
    err = np.full(shape, np.nan)
    err[tracks[problem.obs[0]], problem.obs[1]] = problem.observation_errors(state)
    return err


def _dense_values(problem, state, tracks, depth) -> gtsam.Values:
    """The solution as gtsam Values: X, V, B, every landmark L(t), the depth parameters."""
    values = gtsam.Values(state.values)
    for j, t in enumerate(tracks.tolist()):
        values.insert(viba.L(int(t)), state.L[j])
    if depth is not None:
        k = 2 if depth.shift else 1
        for i in problem.prm_keys.tolist():
            values.insert(D(int(i)), np.asarray(state.prm[i, :k], float))
    return values


def _refine_dense(uv, valid, preint, start, landmarks_G, calib, config, scale_px, depth,
                  n_min, on_iteration):  # fmt: skip
    """refine_features' two rounds with the dense solver: (valid, outcome, graph,
    information)."""
    shared = _inertial(preint, start, config, calib)
    args = (shared, landmarks_G, calib, config, scale_px, depth)
    rnd = _dense_round(uv, valid, *args, None, on_iteration)
    err = _dense_errors(rnd[0], rnd[1], rnd[3], valid.shape) * scale_px
    bad = outlier_tracks(err, config)
    if np.any(bad) and int((valid.any(axis=1) & ~bad).sum()) >= n_min:
        valid = valid & ~bad[:, None]
        rnd = _dense_round(uv, valid, *args, (rnd[0], rnd[1], rnd[3]), on_iteration)
    problem, state, res, tracks = rnd
    vals = _dense_values(problem, state, tracks, depth)
    rc = config.refine
    outcome = viba.LMOutcome(vals, res.iterations, res.iterations < rc.lm_max_iterations,
                             res.error)  # fmt: skip

    def build() -> gtsam.NonlinearFactorGraph:  # add_inertial's order: the gauge prior first
        graph = gtsam.NonlinearFactorGraph()
        graph.add(viba.gauge_prior_factor(*shared[3][:2], shared[3][2], is_rotation=True))
        graph.push_back(shared[0])
        _add_visual(graph, uv, valid, calib, config, scale_px, depth, shared[2])
        return graph

    graph = LazyGraph(build)
    return valid, outcome, graph, FeatureInformation(graph, vals, problem, state)


class LazyGraph:
    """The result's gtsam factor graph, built on first use: the covariance stage reads the
    dense solver's information instead, so only a caller that swaps it in, or inspects it,
    pays for its ~300 Python-built factors. Attributes are the graph's (``.graph`` is the
    gtsam object itself, e.g. for gtsam.Marginals)."""

    def __init__(self, build):
        self._build, self._graph = build, None

    @property
    def graph(self) -> gtsam.NonlinearFactorGraph:
        if self._graph is None:
            self._graph = self._build()
        return self._graph

    def __getattr__(self, name: str):
        return getattr(self.graph, name)


def refine_features(
    method: str,
    uv: np.ndarray,
    preint: Preintegration,
    start,
    landmarks_G: np.ndarray,
    calib: Calibration,
    config: InitConfig,
    scale_px: np.ndarray,
    depth: DepthFactors | None = None,
    metric: bool = True,
    on_iteration: viba.IterationHook | None = None,
    solver: str = "gtsam",
) -> FeatureBA | Failure:
    """Levenberg-Marquardt over the states, landmarks (and depth parameters).

    solver "gtsam" (default): gtsam's LevenbergMarquardtOptimizer on the graph; "dense":
    init/dense_lm.py on baselines/feature_problem.py, gtsam's LM step for step, 3-9x less CPU
    (docs/speed.md). Not the default: on ill-conditioned windows (Dep.(AB) over 0.5 s) the
    LM path is chaotic, a rounding difference grows over its iterations, and the dense
    solver (or gtsam on inputs changed at 1e-14) can stop at another optimum than gtsam's.
    Either way the result carries the gtsam graph (the dense solver's built on first use)
    and values.

    uv [T,N,2] normalized observations at the N states (NaN: none); start: the starting
    states (anything with R_G_Ii, p_G_Ii, v_G_Ii [N], e.g. a LinearSolution) in G;
    landmarks_G [T,3] their starting positions (NaN rows are left out); scale_px [T,N] the
    tracker camera's pixels per normalized unit at every observation (``pixel_scale``): the
    residuals, the outlier test and the reported mean residual are in the tracker's pixels
    (where its measurement noise lives; raw pixels by default); on_iteration: the solver's
    cost per iteration (viba.solve_lm: the trace, and the cancellation checkpoint). The
    RefinedSolution's scales are [1] (the depth methods fill in theirs).
    """
    valid = np.isfinite(uv[..., 0]) & np.all(np.isfinite(landmarks_G), axis=1)[:, None]
    valid &= np.isfinite(scale_px) & (scale_px > 0)
    valid &= valid.sum(axis=1, keepdims=True) >= 2
    n_min = config.baselines.min_features
    n = int(valid.any(axis=1).sum())
    why = f"{n} triangulated features seen twice < {n_min}"
    fail = checks.gate(
        "obs.too_few_tracks", n, n_min, why, note="for the VI-BA", option="baseline_min_features"
    )
    if fail is not None:
        return fail
    if solver not in ("dense", "gtsam"):
        raise ValueError(f"refine_features: solver must be 'dense' or 'gtsam', got {solver!r}")
    n_kf = int(np.asarray(start.R_G_Ii).shape[0])
    information = None
    try:
        if solver == "dense":
            valid, outcome, graph, information = _refine_dense(
                uv, valid, preint, start, landmarks_G, calib, config, scale_px, depth, n_min,
                on_iteration,
            )  # fmt: skip
        else:
            graph, values, n_kf = _build(uv, valid, preint, start, landmarks_G, calib, config,
                                         scale_px, depth, None)  # fmt: skip
            outcome = viba.solve_lm(graph, values, config, on_iteration)
            err = observation_errors(outcome.values, uv, valid, calib) * scale_px
            bad = outlier_tracks(err, config)
            if np.any(bad) and int((valid.any(axis=1) & ~bad).sum()) >= n_min:
                valid = valid & ~bad[:, None]
                graph, values, n_kf = _build(uv, valid, preint, start, landmarks_G, calib,
                                             config, scale_px, depth, outcome.values)  # fmt: skip
                outcome = viba.solve_lm(graph, values, config, on_iteration)
    except RuntimeError as exc:
        return Failure("nl", "nl.solver", f"Levenberg-Marquardt failed: {exc}")
    if information is not None:
        problem, state = information.problem, information.state
        tracks = np.flatnonzero(valid.any(axis=1))
        err = _dense_errors(problem, state, tracks, valid.shape) * scale_px
    else:
        err = observation_errors(outcome.values, uv, valid, calib) * scale_px
    mean_px = float(np.mean(err[valid])) if np.any(valid) else float("nan")
    refined = viba.refined_solution(method, outcome, n_kf, np.array([1.0]), mean_px, graph,
                                    config.gravity)  # fmt: skip
    refined.metric = metric
    refined.information = information
    kept = valid.any(axis=1)
    L = np.full((uv.shape[0], 3), np.nan)
    for t in np.flatnonzero(kept):
        L[t] = outcome.values.atPoint3(viba.L(int(t)))
    out = FeatureBA(refined, L, kept)
    if depth is not None:
        a = np.full(n_kf, np.nan)
        b = np.full(n_kf, np.nan)
        for i in range(n_kf):
            if outcome.values.exists(D(i)):
                prm = outcome.values.atVector(D(i))
                a[i] = float(np.exp(prm[0]))
                b[i] = float(prm[1]) if depth.shift else 0.0
        out.a, out.b = a, b
    return out


def landmark_depths(landmarks_G: np.ndarray, R_G_Ii: np.ndarray, p_G_Ii: np.ndarray,
                    calib: Calibration) -> np.ndarray:  # fmt: skip
    """[T,N] depth z_Ci of landmarks [T,3] (G) in every state's camera."""
    out = np.empty((landmarks_G.shape[0], R_G_Ii.shape[0]))
    for i in range(R_G_Ii.shape[0]):
        P_I = (landmarks_G - p_G_Ii[i]) @ R_G_Ii[i]
        out[:, i] = (P_I - calib.p_I_C) @ calib.R_I_C[:, 2]
    return out


def depth_start(z: np.ndarray, depth: np.ndarray, shift: bool) -> np.ndarray:
    """[N,2] start [log a_i, b_i] per keyframe from landmark depths z [T,N] and the model's
    depths [T,N]: with shift the least-squares z = a d + b (when a > 0), else a_i =
    median(z / d) and b_i = 0."""
    N = z.shape[1]
    out = np.zeros((N, 2))
    for i in range(N):
        m = np.isfinite(depth[:, i]) & np.isfinite(z[:, i]) & (z[:, i] > 0) & (depth[:, i] > 0)
        if not np.any(m):
            continue
        if shift and m.sum() >= 3:
            A = np.c_[depth[m, i], np.ones(int(m.sum()))]
            a, b = np.linalg.lstsq(A, z[m, i], rcond=None)[0]
            if a > 0:
                out[i] = np.log(a), b
                continue
        out[i, 0] = np.log(np.median(z[m, i] / depth[m, i]))
    return out
