"""Ours (FF): the feature-free linear system, then the feature-free VI-BA (paper
Eq. reproj_feature_free) over IMU states and regional scales only. Needs the model's point
maps, no feature tracks."""

from __future__ import annotations

from ffinit_core.init.checks import LINEAR_CHECKS, REFINED_CHECKS
from ffinit_core.init.refine_ff import refine_ff
from ffinit_core.methods.base import AttemptContext, Method
from ffinit_core.methods.stages import (
    feature_free_linear,
    finish_refined,
    refinement,
    regional_scales,
)


def run(ctx: AttemptContext) -> None:
    inliers, sol = feature_free_linear(ctx)
    regions = regional_scales(ctx, inliers)
    args = (ctx.window, ctx.preint, inliers, sol, regions, ctx.config, ctx.calib, ctx.camera)
    finish_refined(ctx, refinement(ctx, refine_ff, *args))


METHOD = Method(
    "ff", "Ours (FF)", run, uses_prediction=True, uses_tracks=False, samples_point_maps=True,
    doc="feature-free linear system + feature-free VI-BA (scales and IMU states only)",
    checks=LINEAR_CHECKS + REFINED_CHECKS,
)  # fmt: skip
