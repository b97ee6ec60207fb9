"""Scale-constrained VI-BA (paper Eq. nonlinear_system_feature_scale, "Ours (SC)").

Classical VI-BA over keyframe states and the landmarks of the KLT tracks, plus for every
landmark the point-cloud scale residual tying it to its region's scale:

    r_p = p_G_f - (s_j R_G_C0 p̄_f + p_G_C0),   R_G_C0 = R_G_I0 R_I_C, p_G_C0 = R_G_I0 p_I_C + p_G_I0

with p̄_f bilinearly interpolated in keyframe 0's predicted point map at the track's pixel,
j the region of p̄_f, and sigma POINT_SIGMA_REL * |s p̄_f| / conf_f (the model's relative
depth error, tighter where it is confident). Smoothness and scale prior as in FF.
"""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np

from ffinit_core.features.klt import Tracks
from ffinit_core.init import checks, viba
from ffinit_core.init.landmarks import (
    camera_pose_factors,
    reprojection_summary,
    solve_rejecting_tracks,
    triangulate,
    warm_start,
)
from ffinit_core.init.records import (
    Failure,
    LinearSolution,
    Preintegration,
    RefinedSolution,
    Regions,
    Samples,
    Window,
)
from ffinit_core.init.refine_ff import (
    empty_region_prior,
    initial_scales,
    scale_prior_factor,
    smoothness_factor,
)
from ffinit_core.init.regions import assign_regions
from ffinit_core.models.base import Prediction
from ffinit_core.options import InitConfig
from ffinit_core.types import Calibration

#: Relative sigma of a predicted point at confidence 1 (a few % depth error, DESIGN §8).
POINT_SIGMA_REL = 0.02
#: Tracks whose triangulation is this badly conditioned start on the point cloud instead.
MIN_TRIANGULATION_RATIO = 1e-8


def interpolate_point_map(
    points: np.ndarray, conf: np.ndarray, pixels: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear p̄ [T,3] and conf [T] of an organised map [H,W,3] at pixels [T,2]; conf 0
    where any of the four neighbours is invalid or the pixel is outside the map."""
    h, w = conf.shape
    px = np.asarray(pixels, dtype=np.float64)
    j0 = np.floor(px[:, 0]).astype(int)
    i0 = np.floor(px[:, 1]).astype(int)
    inside = (j0 >= 0) & (i0 >= 0) & (j0 < w - 1) & (i0 < h - 1)
    j0, i0 = np.clip(j0, 0, w - 2), np.clip(i0, 0, h - 2)
    fx, fy = (px[:, 0] - j0)[:, None], (px[:, 1] - i0)[:, None]
    P = np.asarray(points, dtype=np.float64)
    C = np.asarray(conf, dtype=np.float64)
    corners = [(i0, j0), (i0, j0 + 1), (i0 + 1, j0), (i0 + 1, j0 + 1)]
    wts = [(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy]
    p = sum(wt * P[i, j] for wt, (i, j) in zip(wts, corners, strict=True))
    c = sum(wt[:, 0] * C[i, j] for wt, (i, j) in zip(wts, corners, strict=True))
    cmin = np.min(np.stack([C[i, j] for i, j in corners]), axis=0)
    good = inside & (cmin > 0) & np.all(np.isfinite(p), axis=1)
    return p, np.where(good, c, 0.0)


def point_cloud_factor(
    tracks: np.ndarray,
    p_bar: np.ndarray,
    region: int,
    n_regions: int,
    sigma: np.ndarray,
    calib: Calibration,
) -> gtsam.CustomFactor:
    """r_p of the landmarks L(tracks) [m] of one region (keys X(0), S, L(t)...): one factor
    per region keeps the Python callbacks few; analytic Jacobians."""
    q_dir = np.asarray(p_bar, float).reshape(-1, 3) @ calib.R_I_C.T  # R_I_C p̄, [m,3]
    p_I_C = np.asarray(calib.p_I_C, float)
    m = q_dir.shape[0]
    eye_blocks = [np.zeros((3 * m, 3)) for _ in range(m)]
    for k, blk in enumerate(eye_blocks):
        blk[3 * k : 3 * k + 3] = np.eye(3)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        keys = this.keys()
        T0 = values.atPose3(keys[0])
        R0, p0 = T0.rotation().matrix(), T0.translation()
        s, ds = viba.softplus_scale(values.atVector(keys[1]))
        q = s[region] * q_dir + p_I_C  # the predicted points in I0
        L = np.stack([values.atPoint3(k) for k in keys[2:]])
        r = (L - (q @ R0.T + p0)).reshape(-1)
        if H is not None:
            # d/d omega of -(R0 Exp(w) q) = R0 [q]x ; d/d v of -(p0 + R0 v) = -R0
            J0 = np.empty((m, 3, 6))
            J0[:, :, :3] = R0 @ viba.skew(q)
            J0[:, :, 3:] = -R0
            JS = np.zeros((3 * m, n_regions))
            JS[:, region] = -(q_dir @ R0.T).reshape(-1) * ds[region]
            H[0] = J0.reshape(3 * m, 6)
            H[1] = JS
            for k, blk in enumerate(eye_blocks):
                H[2 + k] = blk
        return r

    noise = gtsam.noiseModel.Diagonal.Sigmas(np.repeat(np.asarray(sigma, float), 3))
    keys = [viba.X(0), viba.S] + [viba.L(int(t)) for t in tracks]
    return gtsam.CustomFactor(noise, keys, error)


def refine_sc(
    window: Window,
    preint: Preintegration,
    samples: Samples,
    linear: LinearSolution,
    regions: Regions,
    tracks: Tracks,
    prediction: Prediction,
    config: InitConfig,
    calib: Calibration,
    camera: Any,
    on_iteration: viba.IterationHook | None = None,
) -> RefinedSolution | Failure:
    """SC VI-BA from the linear solution. ``samples`` are not used (the visual term is the
    tracks'); they stay in the signature so all refinements are called alike.
    on_iteration: the solver's cost per iteration (viba.solve_lm)."""
    p_bar, conf = interpolate_point_map(
        prediction.points_C0[0], prediction.conf[0], tracks.pixels[:, 0]
    )
    keep = conf > 0
    fail = checks.gate(
        "obs.too_few_tracks", int(keep.sum()), config.accept.min_tracks,
        lambda: f"{int(keep.sum())} tracks on valid point-map cells < {config.accept.min_tracks}",
    )  # fmt: skip
    if fail is not None:
        return fail
    pixels, valid, p_bar, conf = tracks.pixels[keep], tracks.valid[keep], p_bar[keep], conf[keep]
    n_regions = regions.n * regions.n
    region = assign_regions(regions, p_bar)
    s_start = initial_scales(linear, n_regions, config)
    # Landmarks start triangulated from the linear keyframe poses: consistent with the
    # tracks from the first iteration, so the robust loss never sees the gross residuals
    # a far-off scale would give. Untriangulable ones start on the scaled point cloud.
    R0, p0 = viba.orthonormal(linear.R_G_Ii[0]), linear.p_G_Ii[0]
    q = s_start[region][:, None] * (p_bar @ calib.R_I_C.T) + calib.p_I_C
    L_cloud = q @ R0.T + p0
    L_tri, ratio = triangulate(pixels, valid, linear.R_G_Ii, linear.p_G_Ii, calib, camera)
    good_tri = np.all(np.isfinite(L_tri), axis=1) & (ratio > MIN_TRIANGULATION_RATIO)
    L0 = np.where(good_tri[:, None], L_tri, L_cloud)
    depth = np.linalg.norm(s_start[region][:, None] * p_bar, axis=1)
    sigma = POINT_SIGMA_REL * np.maximum(depth, 1e-3) / conf

    def build(sel: np.ndarray, previous: gtsam.Values | None):
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        n_kf = viba.add_inertial(graph, values, preint, linear, config, calib)
        values.insert(viba.S, viba.inverse_softplus_scale(s_start))
        old = np.flatnonzero(sel)
        for t, t_old in enumerate(old):
            start = L0[t_old] if previous is None else previous.atPoint3(viba.L(int(t_old)))
            values.insert(viba.L(t), start)
        for j in np.unique(region[old]):
            new = np.flatnonzero(region[old] == j)
            graph.add(
                point_cloud_factor(new, p_bar[old[new]], int(j), n_regions, sigma[old[new]], calib)
            )
        if previous is not None:
            warm_start(values, previous, n_kf)
        for f in camera_pose_factors(pixels[sel], valid[sel], calib, camera, config):
            graph.add(f)
        smooth = smoothness_factor(regions.n, config.refine.smoothness_weight)
        if smooth is not None:
            graph.add(smooth)
        if config.refine.scale_prior_sigma is not None:
            graph.add(scale_prior_factor(s_start, config.refine.scale_prior_sigma))
        used = np.bincount(region[old], minlength=n_regions)[:n_regions] > 0
        weak = empty_region_prior(s_start, used)
        if weak is not None:
            graph.add(weak)
        return graph, values, n_kf

    try:
        outcome, graph, n_kf, sel = solve_rejecting_tracks(
            build, pixels, valid, calib, camera, config, on_iteration
        )
    except RuntimeError as exc:
        return Failure("nl", "nl.solver", f"Levenberg-Marquardt failed: {exc}")
    scales = viba.softplus_scale(outcome.values.atVector(viba.S))[0]
    mean_px, per_frame, per_region = reprojection_summary(
        outcome.values, pixels[sel], valid[sel], calib, camera, region[sel], n_regions
    )
    return viba.refined_solution(
        "sc", outcome, n_kf, scales, mean_px, graph, config.gravity, per_frame, per_region
    )
