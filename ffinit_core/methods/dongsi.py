"""Dong-Si & Mourikis as OpenVINS's dynamic initializer runs it: the continuous tracker over
every frame of the window, its own pose times and features (OpenVINS's selection rule, at
least max(2, floor(L)) observations per feature), the closed form over feature positions,
velocity and gravity, then the feature VI-BA (paper Eq. linear_feature,
nonlinear_system_feature) with OpenVINS's iteration cap (``dongsi_max_iterations``, 50) and
without the mean-residual gate OpenVINS does not have (``dongsi_residual_gate``, off). No
model. Tracking and selection are timed as "sampling" (the
observation stage of the timing contract). Its keyframes are the selected poses.
"""

from __future__ import annotations

from ffinit_core.baselines.dongsi import min_measurements, select_poses
from ffinit_core.baselines.records import PoseSelection
from ffinit_core.imu import rotation_angle_deg
from ffinit_core.init.checks import REFINED_CHECKS, gate
from ffinit_core.methods.base import AttemptContext, Method
from ffinit_core.methods.stages import dongsi_start, feature_refinement


def run(ctx: AttemptContext) -> None:
    res, cfg, opts = ctx.result, ctx.config, ctx.config.baselines
    res.model = "none"
    tracks = ctx.frame_tracks("sampling")
    need_db = opts.dongsi_min_db_ratio * cfg.tracker.max_features
    ctx.check(gate(
        "obs.too_few_tracks", tracks.num_tracks, need_db,
        f"{tracks.num_tracks} features tracked in the window < {need_db:g}", note="tracked",
        option=None,  # dongsi_min_db_ratio x tracker_max_features
    ))  # fmt: skip
    L = cfg.window.window_s
    cols, used, counts = ctx.timed("sampling", select_poses, tracks, L, opts.dongsi_poses)
    frame_index, t_ns = tracks.frame_index[cols], tracks.t_ns[cols]
    rotation = rotation_angle_deg(ctx.sequence.imu, int(t_ns[0]), int(t_ns[-1]),
                                  ctx.preint.bias_gyro)  # fmt: skip
    ctx.report("pose_selection", PoseSelection(frame_index, t_ns, used, counts,
                                               min_measurements(L), rotation))  # fmt: skip
    ctx.check(gate(
        "obs.too_few_poses", cols.size, opts.dongsi_poses,
        f"{cols.size} pose times < {opts.dongsi_poses}",
    ))  # fmt: skip
    ctx.check(gate(
        "obs.too_few_tracks", used.size, opts.min_features,
        f"{used.size} features seen at >= {min_measurements(L)} pose times "
        f"< {opts.min_features}", note="at the pose times", option="baseline_min_features",
    ))  # fmt: skip
    ctx.check(gate(
        "obs.low_rotation", rotation, opts.dongsi_min_rotation_deg,
        f"rotation over the poses {rotation:.1f} deg < {opts.dongsi_min_rotation_deg:g} deg",
        note="over the selected poses", option="dongsi_min_rotation",
    ))  # fmt: skip
    preint = ctx.use_poses(frame_index, rotation)
    uv = tracks.uv[used][:, cols]
    sol, front, L_G = dongsi_start(ctx, uv, preint, num_poses=cols.size)
    # The MLE as OpenVINS runs it: its iteration cap, no mean-residual gate unless asked.
    cap = (opts.dongsi_max_iterations, "dongsi_max_iterations")
    feature_refinement(ctx, "dongsi", uv[front], preint, sol, L_G, max_iterations=cap,
                       residual_gate=opts.dongsi_residual_gate)  # fmt: skip


METHOD = Method(
    "dongsi", "Dong-Si", run, uses_prediction=False, uses_tracks=True,
    doc="Dong-Si closed form on the tracker's features at OpenVINS's pose times + feature "
    "VI-BA (OpenVINS default); no model",
    checks=(
        "obs.too_few_tracks", "obs.too_few_poses", "obs.low_rotation",
        "obs.too_few_measurements", "lin.ill_conditioned", "lin.nonfinite",
        "lin.gravity_norm", "lin.features_behind", *REFINED_CHECKS,
    ),
)  # fmt: skip
