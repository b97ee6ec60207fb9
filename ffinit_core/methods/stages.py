"""Stage sequences that several methods share, each a plain function of the context.

``feature_free_linear``: samples -> linear system -> RANSAC -> constrained solve -> the
linear acceptance checks (paper Eq. linear_system_scale; FF and SC share it).
``regional_scales``: the scale grid of the refinement. ``finish_refined``: report the
refined solution, the nl checks, then the covariance of the newest state (every method).
``keyframe_tracks`` / ``keyframe_depths``: the continuous tracker's features at the
keyframes and the model's depth there (LC, Dep.(AB), Dep.(Const.)). ``dongsi_start``: Dong-Si's
closed form and its landmarks in front of the cameras (Dong-Si, Dep.(Const.)).
``feature_refinement``: the feature VI-BA, then ``finish_refined`` (the baselines); ``refinement``:
a refinement timed, traced and checked (every method).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ffinit_core.baselines.depth import depth_priors, observation_depths
from ffinit_core.baselines.dongsi import dongsi_linear, in_front
from ffinit_core.baselines.feature_ba import DepthFactors, FeatureBA, refine_features
from ffinit_core.baselines.records import DepthAffine
from ffinit_core.features.tracker import FrameTracks
from ffinit_core.init import acceptance, linear, ransac, sampling
from ffinit_core.init.covariance import newest_covariance
from ffinit_core.init.records import (
    LinearSolution,
    Preintegration,
    RefinedSolution,
    Regions,
    Samples,
)
from ffinit_core.init.refine_checks import check_refined
from ffinit_core.init.regions import compute_regions
from ffinit_core.methods.base import AttemptContext


def feature_free_linear(ctx: AttemptContext) -> tuple[Samples, LinearSolution]:
    """The feature-free closed form on the model's points; returns (inliers, solution)."""
    cfg, res = ctx.config, ctx.result
    ctx.check(sampling.refuse_unreachable(ctx.camera, len(ctx.window.t_ns), cfg))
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


def refinement(ctx: AttemptContext, solve: Callable[..., Any], *args: Any) -> Any:
    """``solve(*args, on_iteration=...)`` timed as refine, its cost per iteration traced
    (the cancellation checkpoint), a Failure ending the attempt."""
    hook = ctx.iteration_hook("refine")
    return ctx.check(ctx.timed("refine", solve, *args, on_iteration=hook))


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


def dongsi_start(
    ctx: AttemptContext, uv: np.ndarray, preint: Preintegration, num_poses: int | None = None
) -> tuple[LinearSolution, np.ndarray, np.ndarray]:
    """Dong-Si's closed form on the features uv [T,N,2] (timed as linear), reported as the
    linear stage (num_poses: Dong-Si's own pose count, with its singular features), and its
    landmarks in front of the cameras: (solution, front mask [T], landmarks in G)."""
    cfg, calib = ctx.config, ctx.calib
    sol, info = ctx.check(ctx.timed("linear", dongsi_linear, uv, preint, calib, cfg))
    ctx.result.linear = sol
    poses = {} if num_poses is None else {
        "num_poses": int(num_poses), "num_singular_features": info["num_singular"],
    }  # fmt: skip
    ctx.result.linear_info = {
        "num_samples": int(info["num_features"]),
        "inlier_ratio": None,
        "singular_values": info["singular_values"],
        "cond": info["cond"],
        **poses,
        "mean_residual": info["mean_residual"],
    }
    ctx.report("linear_solution", sol)
    front = ctx.check(in_front(info["landmarks_I0"], calib, cfg))
    return sol, front, info["landmarks_I0"][front] @ sol.R_G_I0.T


def feature_refinement(
    ctx: AttemptContext,
    method: str,
    uv: np.ndarray,
    preint: Preintegration,
    start: LinearSolution,
    landmarks_G: np.ndarray,
    depth: DepthFactors | None = None,
    scales: Callable[[FeatureBA], np.ndarray] | None = None,
    *,
    max_iterations: tuple[int, str] | None = None,
    residual_gate: bool = True,
) -> None:
    """The feature VI-BA (baselines.feature_ba.refine_features, timed as refine) from the
    start states and landmarks, then ``finish_refined``. With depth factors (Dep.(AB),
    Dep.(Const.)) the scale is the depth's (metric off), the refined per-keyframe affines are
    reported and ``scales(ba)`` gives the refined solution's scales. max_iterations: (cap,
    option) of a method capping the VI-BA with its own option; residual_gate: the nl.residual
    check (finish_refined)."""
    cfg = ctx.config
    if max_iterations is not None:
        cfg = cfg.replace(lm_max_iterations=max_iterations[0])
    args = (method, uv, preint, start, landmarks_G, ctx.calib, cfg, ctx.pixel_scale(uv))
    if depth is not None:
        args += (depth, False)
    ba = refinement(ctx, refine_features, *args)
    if depth is not None:
        frames = np.flatnonzero(np.isfinite(ba.a))
        ctx.report(
            "depth_affine_refined", DepthAffine(frames, ba.a[frames], ba.b[frames], "refined")
        )
    if scales is not None:
        ba.refined.scales = scales(ba)
    finish_refined(ctx, ba.refined, max_iterations=max_iterations, residual_gate=residual_gate)
