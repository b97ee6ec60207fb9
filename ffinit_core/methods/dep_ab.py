"""Dep.(AB) (after Merrill et al. 2023): the model's depth at the tracked features with an
unknown affine (scale and shift) per keyframe, the feature positions eliminated, a closed
form in gravity, velocity and the affines; then the feature VI-BA with affine depth
factors. The depth is the same prediction FF uses (each keyframe's map in its own camera).
"""

from __future__ import annotations

import numpy as np

from ffinit_core.baselines.dep_ab import affine_landmarks, solve_dep_ab
from ffinit_core.baselines.dongsi import MIN_FEATURE_RATIO
from ffinit_core.baselines.feature_ba import (
    DepthFactors,
    depth_start,
    landmark_depths,
)
from ffinit_core.baselines.records import DepthAffine
from ffinit_core.init.checks import REFINED_CHECKS
from ffinit_core.init.landmarks import triangulate_normalized
from ffinit_core.methods.base import AttemptContext, Method
from ffinit_core.methods.stages import feature_refinement, keyframe_depths, keyframe_tracks


def effective_scales(a: np.ndarray, b: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Per keyframe with an affine: median over its observations of (a d + b) / d, the
    metric-over-predicted depth ratio at the features (docs/baselines.md)."""
    out = []
    for i in np.flatnonzero(np.isfinite(a)):
        d = depth[:, i][np.isfinite(depth[:, i])]
        if d.size:
            out.append(float(np.median((a[i] * d + b[i]) / d)))
    return np.asarray(out if out else [np.nan])


def run(ctx: AttemptContext) -> None:
    res, cfg, calib = ctx.result, ctx.config, ctx.calib
    ctx.prediction()
    tracks = keyframe_tracks(ctx, "sampling")
    d = keyframe_depths(ctx, tracks, "sampling")
    uv = tracks.uv
    sol, aff = ctx.check(ctx.timed("linear", solve_dep_ab, uv, d, ctx.preint, calib, cfg))
    res.linear = sol
    res.linear_info = {
        "num_samples": int(np.sum(aff.anchor >= 0)),
        "inlier_ratio": None,
        "singular_values": [float(v) for v in aff.singular_values],
        "cond": aff.cond,
        "mean_residual": aff.residual,
    }
    ctx.report("linear_solution", sol)
    ctx.report("depth_affine", DepthAffine(aff.anchors, aff.a, aff.b, "linear"))
    # landmarks: from their anchor's affine depth, the others triangulated from the states
    L_I0 = affine_landmarks(aff, sol.v_I0, sol.g_I0, uv, d, ctx.preint, calib)
    L_G = L_I0 @ sol.R_G_I0.T
    tri, ratio = triangulate_normalized(uv, tracks.valid, sol.R_G_Ii, sol.p_G_Ii, calib)
    fill = ~np.all(np.isfinite(L_G), axis=1) & (ratio > MIN_FEATURE_RATIO)
    L_G[fill] = tri[fill]
    z = landmark_depths(L_G, sol.R_G_Ii, sol.p_G_Ii, calib)
    factors = DepthFactors(d, depth_start(z, d, shift=True), shift=True)
    feature_refinement(ctx, "dep_ab", uv, ctx.preint, sol, L_G, factors,
                       scales=lambda ba: effective_scales(ba.a, ba.b, d))  # fmt: skip


METHOD = Method(
    "dep_ab", "Dep.(AB)", run, uses_prediction=True, uses_tracks=True,
    doc="closed form in gravity, velocity and a per-keyframe depth affine (Merrill et al.) "
    "+ VI-BA with affine depth factors",
    checks=(
        "obs.no_camera_poses", "obs.too_few_tracks", "lin.rank_deficient",
        "lin.ill_conditioned", "lin.nonfinite", *REFINED_CHECKS,
    ),
)  # fmt: skip
