"""Stage sequences that several methods share, each a plain function of the context.

``feature_free_linear``: samples -> linear system -> RANSAC -> constrained solve -> the
linear acceptance checks (paper Eq. linear_system_scale; FF and SC share it).
``regional_scales``: the scale grid of the refinement. ``finish_refined``: report the
refined solution, the nl checks, then the covariance of the newest state (every method).
``keyframe_tracks`` / ``keyframe_depths``: the continuous tracker's features at the
keyframes and the model's depth there (LC, Dep.(AB), Dep.(Const.)).
"""

from __future__ import annotations

import numpy as np

from ffinit_core.baselines.depth import depth_priors, observation_depths
from ffinit_core.features.tracker import FrameTracks
from ffinit_core.init import acceptance, linear, ransac, sampling
from ffinit_core.init.covariance import newest_covariance
from ffinit_core.init.records import LinearSolution, RefinedSolution, Regions, Samples
from ffinit_core.init.refine_checks import check_refined
from ffinit_core.init.regions import compute_regions
from ffinit_core.methods.base import AttemptContext


def feature_free_linear(ctx: AttemptContext) -> tuple[Samples, LinearSolution]:
    """The feature-free closed form on the model's points; returns (inliers, solution)."""
    cfg, res = ctx.config, ctx.result
    pred = ctx.prediction()
    samples = ctx.check(ctx.timed("sampling", sampling.sample_points, pred, ctx.camera, cfg))
    ctx.report("samples", samples)
    system = ctx.timed("linear", linear.build_linear_system, samples, ctx.preint, ctx.calib, cfg)
    res.linear_info = {
        "num_samples": len(samples),
        "singular_values": system.singular_values.tolist(),
        "sv_block": system.sv_block.tolist(),
        "cond": system.cond,
        "cond_block": system.cond_block,
        "rank": system.rank,
        "inlier_ratio": None,
    }
    ctx.report("linear_system", system)
    ctx.check(linear.check_rank(system, cfg))
    mask, x = None, None
    if cfg.ransac.enabled:
        progress = ctx.iteration_hook("ransac")
        rr = ctx.check(
            ctx.timed("ransac", ransac.run_ransac, system, samples, cfg, progress=progress)
        )
        mask, x = rr.inlier_mask, rr.x  # x: RANSAC's last refit, on exactly these inliers
        res.linear_info["inlier_ratio"] = rr.inlier_ratio
        res.linear_info["ransac_iterations"] = rr.iterations
        ctx.report("ransac", rr)
        ctx.check(linear.check_rank(system, cfg, mask))
    else:
        res.linear_info["inlier_ratio"] = 1.0
    if x is None:
        x = ctx.timed("linear", linear.solve_system, system, mask, cfg.gravity)
    mean_res = linear.mean_weighted_residual(system, x, mask)
    sol = linear.linear_solution(x, ctx.preint, mean_res)
    res.linear = sol
    res.linear_info["mean_residual"] = mean_res
    ctx.report("linear_solution", sol)
    ctx.check(acceptance.check_linear(sol, system, mask, cfg))
    return (samples if mask is None else samples.subset(mask)), sol


def regional_scales(ctx: AttemptContext, inliers: Samples) -> Regions:
    """The n x n scale grid on the principal plane of the inlier points (timed as refine)."""
    regions = ctx.timed("refine", compute_regions, inliers.points_C0, ctx.config.refine.grid_n)
    ctx.report("regions", regions)
    return regions


def finish_refined(
    ctx: AttemptContext, refined: RefinedSolution, *,
    max_iterations: tuple[int, str] | None = None, residual_gate: bool = True,
) -> None:  # fmt: skip
    """Report the refined solution, run the nl checks (check_refined's options), then the
    covariance stage."""
    ctx.result.refined = refined
    ctx.report("refined", refined)
    ctx.check(check_refined(refined, ctx.config, max_iterations=max_iterations,
                            residual_gate=residual_gate))  # fmt: skip
    cov = ctx.check(ctx.timed("covariance", newest_covariance, refined, ctx.config))
    ctx.result.covariance = cov
    ctx.report("covariance", cov)


def keyframe_tracks(ctx: AttemptContext, timing_key: str) -> FrameTracks:
    """The continuous tracker's features at the keyframes, those seen at two or more."""
    tracks = ctx.frame_tracks(timing_key)
    return tracks.at_frames(ctx.window.frame_index, min_observations=2)


def keyframe_depths(ctx: AttemptContext, tracks: FrameTracks, timing_key: str) -> np.ndarray:
    """The model's depth [T,N] of every keyframe observation (NaN: none), reported as the
    depth priors."""
    maps = ctx.depth(timing_key)
    d, px = ctx.timed(timing_key, observation_depths, tracks.uv, maps, ctx.camera)
    ctx.report("depth_priors", depth_priors(d, px))
    return d
