"""Ours (SC): the feature-free linear system, then the scale-constrained VI-BA (paper
Eq. nonlinear_system_feature_scale): landmarks from KLT tracks tied to the regional scales
of the point map. Needs the point maps and the tracks."""

from __future__ import annotations

from ffinit_core.init.checks import LINEAR_CHECKS, REFINED_CHECKS
from ffinit_core.init.refine_sc import refine_sc
from ffinit_core.methods.base import AttemptContext, Method
from ffinit_core.methods.stages import (
    feature_free_linear,
    finish_refined,
    refinement,
    regional_scales,
)


def run(ctx: AttemptContext) -> None:
    ctx.prediction()
    tracks = ctx.tracks("refine")  # KLT time counts as refinement (the timing contract)
    inliers, sol = feature_free_linear(ctx)
    regions = regional_scales(ctx, inliers)
    args = (ctx.window, ctx.preint, inliers, sol, regions, tracks, ctx.prediction(),
            ctx.config, ctx.calib, ctx.camera)  # fmt: skip
    finish_refined(ctx, refinement(ctx, refine_sc, *args))


METHOD = Method(
    "sc", "Ours (SC)", run, uses_prediction=True, uses_tracks=True, samples_point_maps=True,
    doc="feature-free linear system + scale-constrained VI-BA on KLT landmarks",
    checks=LINEAR_CHECKS + ("obs.too_few_tracks",) + REFINED_CHECKS,
)  # fmt: skip
