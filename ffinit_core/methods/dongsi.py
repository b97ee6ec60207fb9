"""Dong-Si & Mourikis (the OpenVINS default): closed form over feature positions, velocity
and gravity on KLT tracks, then VI-BA over IMU states and landmarks (paper Eq.
linear_feature, nonlinear_system_feature). No model. Its closed form is reported as the
linear stage and the KLT time as "sampling" (the observation stage of the timing contract).
"""

from __future__ import annotations

from ffinit_core.baselines.dongsi import refine_dongsi, solve_dongsi
from ffinit_core.init.checks import REFINED_CHECKS
from ffinit_core.methods.base import AttemptContext, Method
from ffinit_core.methods.stages import finish_refined


def run(ctx: AttemptContext) -> None:
    res = ctx.result
    res.model = "none"
    tracks = ctx.tracks("sampling")
    common = (ctx.window, ctx.preint, tracks)
    rest = (ctx.config, ctx.calib, ctx.camera)
    sol, info = ctx.check(ctx.timed("linear", solve_dongsi, *common, *rest))
    res.linear = sol
    res.linear_info = {
        "num_samples": int(tracks.num_tracks),
        "inlier_ratio": None,
        "singular_values": [float(v) for v in info.get("singular_values", [])],
        "dongsi": info,
    }
    ctx.report("linear_solution", sol)
    hook = ctx.iteration_hook("refine")
    refined = ctx.check(ctx.timed("refine", refine_dongsi, *common, sol, *rest, on_iteration=hook))
    finish_refined(ctx, refined)


METHOD = Method(
    "dongsi", "Dong-Si", run, uses_prediction=False, uses_tracks=True,
    doc="Dong-Si closed form on KLT tracks + feature VI-BA (OpenVINS default); no model",
    checks=("obs.too_few_tracks", "obs.low_parallax", "lin.ill_conditioned", *REFINED_CHECKS),
)  # fmt: skip
