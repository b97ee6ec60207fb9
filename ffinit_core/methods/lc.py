"""LC (loosely coupled, after VINS-Mono): the model's up-to-scale camera poses of the keyframes
(the same prediction FF uses, its camera head) aligned with the preintegrated IMU, gyroscope
bias first, then scale, velocities and gravity, gravity refined with |g| fixed; then the
feature VI-BA (paper Eq. nonlinear_system_feature) on the continuous tracker's features at
the keyframes, started from the aligned trajectory. The alignment is the linear stage; the
tracks serve only the refinement, so their time counts as refinement (as SC's).
"""

from __future__ import annotations

import numpy as np

from ffinit_core.baselines.dongsi import MIN_FEATURE_RATIO
from ffinit_core.baselines.feature_ba import landmark_depths
from ffinit_core.baselines.lc import align, aligned_states, gyro_bias
from ffinit_core.init.checks import REFINED_CHECKS
from ffinit_core.init.landmarks import triangulate_normalized
from ffinit_core.methods.base import AttemptContext, Method, camera_poses_given, no_camera_poses
from ffinit_core.methods.stages import feature_refinement, keyframe_tracks
from ffinit_core.models.base import camera_poses


def run(ctx: AttemptContext) -> None:
    res, cfg, calib = ctx.result, ctx.config, ctx.calib
    pred = ctx.prediction()
    tracks = keyframe_tracks(ctx, "refine")  # for the refinement only (timed as refine)
    poses = ctx.check(camera_poses(pred) or no_camera_poses(pred))
    camera_poses_given()
    R_C0_Ck, p_C0_Ck = poses
    args = (R_C0_Ck, ctx.preint, ctx.sequence.imu, ctx.window.t_ns, calib, cfg.gravity)
    b_g, preint, rot_res = ctx.timed("linear", gyro_bias, *args)
    al = ctx.check(ctx.timed("linear", align, R_C0_Ck, p_C0_Ck, preint, calib, cfg))
    linear, trajectory = aligned_states(al, R_C0_Ck, p_C0_Ck, calib, b_g, rot_res)
    res.linear = linear
    res.linear_info = {
        "num_samples": int(R_C0_Ck.shape[0]),
        "inlier_ratio": None,
        "singular_values": [float(v) for v in al.singular_values],
        "g_norm_free": al.g_norm_free,
        "b_g": [float(v) for v in b_g],
        "rotation_residual_rad": rot_res,
        "mean_residual": al.residual,
    }
    ctx.report("aligned_trajectory", trajectory)
    ctx.report("linear_solution", linear)
    L_G, ratio = ctx.timed("refine", triangulate_normalized, tracks.uv, tracks.valid,
                           linear.R_G_Ii, linear.p_G_Ii, calib)  # fmt: skip
    z0 = landmark_depths(L_G, linear.R_G_Ii[:1], linear.p_G_Ii[:1], calib)[:, 0]
    keep = np.all(np.isfinite(L_G), axis=1) & (ratio > MIN_FEATURE_RATIO) & (z0 > 0)
    feature_refinement(ctx, "lc", tracks.uv[keep], preint, linear, L_G[keep])


METHOD = Method(
    "lc", "LC", run, uses_prediction=True, uses_tracks=True,
    doc="the model's camera poses aligned with the IMU (VINS-Mono) + feature VI-BA",
    checks=(
        "obs.no_camera_poses", "lin.rank_deficient", "lin.alignment", "lin.negative_scale",
        "obs.too_few_tracks", *REFINED_CHECKS,
    ),
)  # fmt: skip
