"""Dep.(Const.) (after Zhou et al. 2022): Dong-Si's closed form on the tracked features at the
keyframes as the initial guess, then the feature VI-BA with the model's depth as additional
factors with one scale per keyframe. No shift term: the paper notes VGGT's scale
normalization prevents it, and leaves it out (so does this).
"""

from __future__ import annotations

import numpy as np

from ffinit_core.baselines.feature_ba import (
    DepthFactors,
    depth_start,
    landmark_depths,
)
from ffinit_core.init.checks import REFINED_CHECKS
from ffinit_core.methods.base import AttemptContext, Method
from ffinit_core.methods.stages import (
    dongsi_start,
    feature_refinement,
    keyframe_depths,
    keyframe_tracks,
)


def run(ctx: AttemptContext) -> None:
    calib = ctx.calib
    ctx.prediction()
    tracks = keyframe_tracks(ctx, "sampling")
    d = keyframe_depths(ctx, tracks, "sampling")
    sol, front, L_G = dongsi_start(ctx, tracks.uv, ctx.preint)
    z = landmark_depths(L_G, sol.R_G_Ii, sol.p_G_Ii, calib)
    factors = DepthFactors(d[front], depth_start(z, d[front], shift=False), shift=False)
    feature_refinement(ctx, "dep_const", tracks.uv[front], ctx.preint, sol, L_G, factors,
                       scales=lambda ba: keyframe_scales(ba.a))  # fmt: skip


def keyframe_scales(a: np.ndarray) -> np.ndarray:
    """The refined scale of every keyframe with a depth factor ([NaN] when none has one)."""
    frames = np.flatnonzero(np.isfinite(a))
    return a[frames] if frames.size else np.array([np.nan])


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
