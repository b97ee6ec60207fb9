"""Dong-Si closed form and its VI-BA on noise-free and degenerate constructed features."""

from __future__ import annotations

import numpy as np
from test_refine_ff import angle_deg
from test_refine_problem import make_problem, make_tracks

from ffinit_core.baselines.dongsi import parallax_deg, refine_dongsi, solve_dongsi
from ffinit_core.features.klt import Tracks
from ffinit_core.init.records import Failure, LinearSolution, RefinedSolution
from ffinit_core.init.refine_checks import check_refined
from ffinit_core.options import InitConfig


def _tracks(prob, **kw) -> Tracks:
    px, valid, _ = make_tracks(prob, **kw)
    return Tracks(px, valid)


def test_noise_free_features_give_gravity_and_velocity():
    cfg = InitConfig()
    for seed in range(3):
        prob = make_problem(seed=seed)
        tracks = _tracks(prob)
        out = solve_dongsi(prob.window, prob.preint, tracks, cfg, prob.calib, prob.camera)
        assert not isinstance(out, Failure), out
        lin, info = out
        assert isinstance(lin, LinearSolution) and lin.scale == 1.0
        assert angle_deg(lin.g_I0, prob.g_I0) < 0.05
        assert np.linalg.norm(lin.v_I0 - prob.v_I0) < 0.01
        assert abs(np.linalg.norm(lin.g_I0) - 9.81) < 1e-9
        # the eliminated features come back at their true positions (I0 frame)
        _, _, L_G = make_tracks(prob)
        L_I0 = (L_G - prob.p_G_Ii[0]) @ prob.R_G_Ii[0]
        m = info["track_mask"]
        assert np.abs(info["landmarks_I0"][m] - L_I0[m]).max() < 1e-3
        ref = refine_dongsi(prob.window, prob.preint, tracks, lin, cfg, prob.calib, prob.camera)
        assert isinstance(ref, RefinedSolution) and ref.method == "dongsi"
        assert angle_deg(ref.g_I0, prob.g_I0) < 0.05
        assert np.linalg.norm(ref.v_I0 - prob.v_I0) < 0.01
        assert ref.mean_residual_px < 1e-2 and list(ref.scales) == [1.0]
        assert check_refined(ref, cfg) is None


def test_refinement_improves_a_perturbed_start_with_pixel_noise():
    cfg = InitConfig()
    prob = make_problem(seed=1)  # prob.linear: gravity 1° off, velocity 5 cm/s off
    tracks = _tracks(prob, pixel_noise_px=0.3)
    ref = refine_dongsi(prob.window, prob.preint, tracks, prob.linear, cfg, prob.calib, prob.camera)
    assert angle_deg(ref.g_I0, prob.g_I0) < 0.3 < angle_deg(prob.linear.g_I0, prob.g_I0)
    assert 0.15 < ref.mean_residual_px < 0.5  # ~ the 0.3 px noise per axis


def test_too_few_tracks_is_an_obs_failure():
    prob = make_problem(seed=0)
    tracks = _tracks(prob, n_tracks=10)
    out = solve_dongsi(prob.window, prob.preint, tracks, InitConfig(), prob.calib, prob.camera)
    assert isinstance(out, Failure) and out.reason == "obs.too_few_tracks"
    assert out.measured == 10 and out.threshold == 15


def test_pure_rotation_has_no_parallax_and_fails_with_its_category():
    prob = make_problem(seed=0)
    tracks = _tracks(prob)
    # Rotation-only tracks: keyframe i sees keyframe 0's bearings rotated by R_Ci_C0.
    R_I_C = prob.calib.R_I_C
    cam = prob.camera
    px0 = tracks.pixels[:, 0]
    rays = np.c_[(px0 - [cam.cx, cam.cy]) / [cam.fx, cam.fy], np.ones(len(px0))]
    for i in range(1, 5):
        R_Ci_C0 = R_I_C.T @ prob.preint.R_I0_Ii[i].T @ R_I_C
        q = rays @ R_Ci_C0.T
        tracks.pixels[:, i] = q[:, :2] / q[:, 2:] * [cam.fx, cam.fy] + [cam.cx, cam.cy]
    assert np.median(parallax_deg(tracks, prob.preint, prob.calib, cam)) < 1e-6
    out = solve_dongsi(prob.window, prob.preint, tracks, InitConfig(), prob.calib, prob.camera)
    assert isinstance(out, Failure) and out.reason == "obs.low_parallax" and out.category == "obs"
    # with the parallax gate off, no feature can be triangulated
    cfg = InitConfig().replace(min_parallax_deg=0.0)
    out = solve_dongsi(prob.window, prob.preint, tracks, cfg, prob.calib, prob.camera)
    assert isinstance(out, Failure) and out.reason == "obs.too_few_tracks" and out.measured == 0


def test_two_keyframes_cannot_separate_velocity_from_gravity():
    # Between two keyframes only v dt - g dt²/2 is observed: the [v, g] system has rank 3.
    prob = make_problem(seed=0, n_kf=2)
    tracks = _tracks(prob)
    cfg = InitConfig().replace(klt_min_track_length=2)
    out = solve_dongsi(prob.window, prob.preint, tracks, cfg, prob.calib, prob.camera)
    # rank 3 of 6: the condition number of the [v, g] system is infinite (its own check,
    # lin.ill_conditioned, measured against max_cond_block)
    assert isinstance(out, Failure) and out.reason == "lin.ill_conditioned"
    assert out.measured > cfg.accept.max_cond_block
