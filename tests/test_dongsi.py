"""Dong-Si as OpenVINS runs it: the pose / feature selection rule worked by hand, the closed
form and its VI-BA exact on noise-free constructed features, and degenerate inputs refused
with their category."""

from __future__ import annotations

import numpy as np
from test_refine_ff import angle_deg
from test_refine_problem import make_problem, make_tracks

from ffinit_core.baselines.dongsi import dongsi_linear, in_front, min_measurements, select_poses
from ffinit_core.baselines.feature_ba import refine_features
from ffinit_core.features.tracker import FrameTracks
from ffinit_core.init.records import Failure, LinearSolution
from ffinit_core.options import InitConfig

T0 = 1_000_000_000
STEP = 50_000_000  # 20 Hz


def _frame_tracks(seen: list[list[int]], n_frames: int) -> FrameTracks:
    """Tracks over n_frames frames at 20 Hz; feature k observed in frames seen[k]."""
    px = np.full((len(seen), n_frames, 2), np.nan)
    for k, frames in enumerate(seen):
        px[k, frames] = 100.0 + k
    t = T0 + STEP * np.arange(n_frames, dtype=np.int64)
    return FrameTracks(np.arange(len(seen)), np.arange(n_frames), t, px, px / 500.0)


def test_min_measurements_is_floor_of_the_window_but_at_least_two():
    # OpenVINS: (int)init_window_time; below 1 s that is 0 and admits single observations
    assert [min_measurements(L) for L in (0.5, 1.0, 1.9, 2.0, 3.7)] == [2, 2, 2, 2, 3]


def test_pose_selection_follows_the_openvins_rule_worked_by_hand():
    # 2 s at 20 Hz (41 frames), 6 poses: pose_dt = 2 / 7 = 0.2857 s. The newest frame (2.0 s)
    # is a pose; a feature seen everywhere contributes 0.0, 0.3, 0.6, 0.9, 1.2, 1.5 (each
    # >= 0.2857 s from the others; 1.8 is 0.2 s from 2.0) and 2.0 itself (it is a pose).
    tracks = _frame_tracks([list(range(41)), [40], [3, 4], [0, 6, 40]], 41)
    cols, used, counts = select_poses(tracks, 2.0, 6)
    assert (cols * 0.05).round(2).tolist() == [0.0, 0.3, 0.6, 0.9, 1.2, 1.5, 2.0]
    # feature 1: one observation; feature 2: 0.15 and 0.2 s are within pose_dt of the poses
    # (0.0, 0.3); feature 3: 0.0, 0.3 and 2.0 are all poses (accepted)
    assert used.tolist() == [0, 3] and counts.tolist() == [7, 3]


def test_single_observation_features_are_not_used_at_half_a_second():
    # L = 0.5 s: OpenVINS's floor(L) = 0 would use feature 1 (seen once); here it needs two
    tracks = _frame_tracks([list(range(11)), [5], [0, 10]], 11)
    cols, used, _ = select_poses(tracks, 0.5, 6)
    assert used.tolist() == [0, 2]
    assert (cols * 0.05).round(2).tolist() == [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]


def _uv(prob, **kw) -> np.ndarray:
    px, valid, L = make_tracks(prob, **kw)
    cam = prob.camera
    uv = np.stack([(px[..., 0] - cam.cx) / cam.fx, (px[..., 1] - cam.cy) / cam.fy], -1)
    uv[~valid] = np.nan
    return uv, L


def test_noise_free_features_give_the_exact_gravity_velocity_and_landmarks():
    cfg = InitConfig()
    for seed in range(3):
        prob = make_problem(seed=seed)
        uv, L_G = _uv(prob)
        out = dongsi_linear(uv, prob.preint, prob.calib, cfg)
        assert not isinstance(out, Failure), out
        lin, info = out
        assert isinstance(lin, LinearSolution) and lin.metric and lin.scale == 1.0
        assert angle_deg(lin.g_I0, prob.g_I0) < 0.01
        assert np.linalg.norm(lin.v_I0 - prob.v_I0) < 0.002
        assert abs(np.linalg.norm(lin.g_I0) - 9.81) < 1e-9
        # the eliminated features come back at their true positions (I0 frame)
        L_I0 = L_G @ prob.R_G_Ii[0]
        m = info["feature_mask"]
        assert np.abs(info["landmarks_I0"][m] - L_I0[m]).max() < 1e-3
        front = in_front(info["landmarks_I0"], prob.calib, cfg)
        assert front[m].all() and not front[~m].any()
        start = info["landmarks_I0"] @ lin.R_G_I0.T
        scale_px = np.full(uv.shape[:2], prob.camera.fx)
        ba = refine_features("dongsi", uv, prob.preint, lin, start, prob.calib, cfg, scale_px)
        ref = ba.refined
        assert ref.method == "dongsi" and ref.metric and ref.converged
        assert angle_deg(ref.g_I0, prob.g_I0) < 0.01
        assert np.linalg.norm(ref.v_I0 - prob.v_I0) < 0.002
        assert ref.mean_residual_px < 1e-2


def test_refinement_improves_a_perturbed_start_with_pixel_noise():
    cfg = InitConfig()
    prob = make_problem(seed=1)  # prob.linear: gravity 1° off, velocity 5 cm/s off
    uv, L_G = _uv(prob, pixel_noise_px=0.3)
    scale_px = np.full(uv.shape[:2], prob.camera.fx)
    ba = refine_features("dongsi", uv, prob.preint, prob.linear, L_G, prob.calib, cfg, scale_px)
    ref = ba.refined
    assert angle_deg(ref.g_I0, prob.g_I0) < 0.3 < angle_deg(prob.linear.g_I0, prob.g_I0)
    assert 0.15 < ref.mean_residual_px < 0.5  # ~ the 0.3 px noise per axis


def test_too_few_features_is_an_obs_failure():
    prob = make_problem(seed=0)
    uv, _ = _uv(prob, n_tracks=5)
    out = dongsi_linear(uv, prob.preint, prob.calib, InitConfig())
    assert isinstance(out, Failure) and out.reason == "obs.too_few_tracks"
    assert out.measured <= 5 and out.threshold == 8


def test_two_poses_cannot_separate_velocity_from_gravity():
    # Between two poses only v dt - g dt²/2 is observed: the [v, g] system has rank 3.
    prob = make_problem(seed=0, n_kf=2)
    uv, _ = _uv(prob)
    out = dongsi_linear(uv, prob.preint, prob.calib, InitConfig())
    # rank 3 of 6: the condition number of the [v, g] system is infinite (its own check,
    # lin.ill_conditioned, measured against max_cond_block)
    assert isinstance(out, Failure) and out.reason == "lin.ill_conditioned"
    assert out.measured > InitConfig().accept.max_cond_block


def test_pure_rotation_leaves_no_feature_to_triangulate():
    prob = make_problem(seed=0)
    uv, _ = _uv(prob)
    # rotation-only observations: pose i sees pose 0's bearings rotated by R_Ci_C0
    R_I_C = prob.calib.R_I_C
    rays = np.c_[uv[:, 0], np.ones(len(uv))]
    for i in range(1, 5):
        q = rays @ (R_I_C.T @ prob.preint.R_I0_Ii[i].T @ R_I_C).T
        uv[:, i] = q[:, :2] / q[:, 2:]
    out = dongsi_linear(uv, prob.preint, prob.calib, InitConfig())
    assert isinstance(out, Failure) and out.category in ("obs", "lin")
