"""Dep.(Const.) (after Zhou et al. 2022): Dong-Si's closed form on the tracked features at the
keyframes as the initial guess, then the feature VI-BA with the model's depth as additional
factors with one scale per keyframe. No shift term: the paper notes VGGT's scale
normalization prevents it, and leaves it out (so does this).
"""

from __future__ import annotations

import numpy as np

from ffinit_core.baselines.dongsi import dongsi_linear, in_front
from ffinit_core.baselines.feature_ba import (
    DepthFactors,
    depth_start,
    landmark_depths,
    refine_features,
)
from ffinit_core.baselines.records import DepthAffine
from ffinit_core.init.checks import REFINED_CHECKS
from ffinit_core.methods.base import AttemptContext, Method
from ffinit_core.methods.stages import finish_refined, keyframe_depths, keyframe_tracks


def run(ctx: AttemptContext) -> None:
    res, cfg, calib = ctx.result, ctx.config, ctx.calib
    ctx.prediction()
    tracks = keyframe_tracks(ctx, "sampling")
    d = keyframe_depths(ctx, tracks, "sampling")
    sol, info = ctx.check(ctx.timed("linear", dongsi_linear, tracks.uv, ctx.preint, calib, cfg))
    res.linear = sol
    res.linear_info = {
        "num_samples": int(info["num_features"]),
        "inlier_ratio": None,
        "singular_values": info["singular_values"],
        "cond": info["cond"],
        "mean_residual": info["mean_residual"],
    }
    ctx.report("linear_solution", sol)
    front = ctx.check(in_front(info["landmarks_I0"], calib, cfg))
    L_G = info["landmarks_I0"][front] @ sol.R_G_I0.T
    z = landmark_depths(L_G, sol.R_G_Ii, sol.p_G_Ii, calib)
    factors = DepthFactors(d[front], depth_start(z, d[front], shift=False), shift=False)
    uv = tracks.uv[front]
    args = ("dep_const", uv, ctx.preint, sol, L_G, calib, cfg, ctx.pixel_scale(uv), factors,
            False)  # fmt: skip
    hook = ctx.iteration_hook("refine")
    ba = ctx.check(ctx.timed("refine", refine_features, *args, on_iteration=hook))
    frames = np.flatnonzero(np.isfinite(ba.a))
    ctx.report("depth_affine_refined", DepthAffine(frames, ba.a[frames], ba.b[frames], "refined"))
    ba.refined.scales = ba.a[frames] if frames.size else np.array([np.nan])
    finish_refined(ctx, ba.refined)


METHOD = Method(
    "dep_const", "Dep.(Const.)", run, uses_prediction=True, uses_tracks=True,
    doc="Dong-Si initial guess + VI-BA with per-keyframe-scale depth factors (Zhou et al.), "
    "no shift",
    checks=(
        "obs.no_camera_poses", "obs.too_few_measurements", "obs.too_few_tracks",
        "lin.ill_conditioned",
        "lin.nonfinite", "lin.gravity_norm", "lin.features_behind", *REFINED_CHECKS,
    ),
)  # fmt: skip
