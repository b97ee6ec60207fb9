"""The linear stage end to end on rendered sequences with known truth, and its failure paths.

Truth: the simulator's ground truth (poses, velocities, biases) and the emulator's recorded
true scale. Numbers measured while writing these tests are in docs/linear.md.
"""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED_DATA

from app.result_json import result_to_json
from ffinit_core.init.records import CATEGORIES, STAGES, Failure, InitResult, Preintegration
from ffinit_core.options import InitConfig
from ffinit_core.pipeline import initialize
from ffinit_core.sim.generate import spec_imu
from ffinit_core.types import NS_PER_S, ImuData

ROOT = Path(__file__).resolve().parents[1]
STATIC_CLIP = SHARED_DATA / "euroc_v101_static"
KEYS = ("gravity_deg_linear", "velocity_mps_linear", "scale_pct_linear")


@pytest.fixture(scope="module")
def clean_seq(sim_seq):
    """2 s TUM-VI rig, noise-free and bias-free IMU."""
    return sim_seq(duration_s=2.0, imu_noise=False, bias=False)


@pytest.fixture(scope="module")
def room1():
    from ffinit_core.io.catalog import load_sequence

    return load_sequence("room1")


def _errors(seq, times, cfg, model=None):
    out = []
    for t in times:
        res = initialize(seq, int(t), cfg, model=model)
        assert res.linear is not None, res.failure
        out.append([res.errors[k] for k in KEYS])
    return np.array(out)


def _window_times(seq, n, start_s=0.5, stop_s=None):
    stop = seq.duration_s - 0.01 if stop_s is None else stop_s
    return seq.t0_ns + (np.linspace(start_s, stop, n) * NS_PER_S).astype(np.int64)


def test_perfect_model_noise_free_imu_is_nearly_exact(clean_seq):
    from ffinit_core.models.emulator import Emulator

    cfg = InitConfig.for_dataset("tumvi", model="perfect")
    E = _errors(clean_seq, _window_times(clean_seq, 24), cfg, Emulator(clean_seq, "perfect"))
    med, worst = np.median(E, axis=0), E.max(axis=0)
    # issue 3: gravity < 0.01 deg, velocity < 0.002 m/s on every window (measured worst
    # 0.0029 deg, 0.0004 m/s with 2 sub-steps per IMU interval in ffinit_core.imu)
    assert worst[0] < 0.01 and worst[1] < 0.002
    # scale: median 0.011 %, worst 0.021 % (the 0.02 % holds for the median; the
    # remaining error is the 200 Hz sampling of the simulated motion, not the solver: with
    # the preintegration taken from the ground truth it drops below 2e-3 %, see below)
    assert med[2] < 0.02 and worst[2] < 0.05


def test_perfect_model_with_exact_preintegration_is_exact(clean_seq):
    """Emulator + sampling + linear solve alone: preintegration from the ground truth."""
    from ffinit_core.camera import model_grid_for
    from ffinit_core.init import linear, metrics, sampling, window
    from ffinit_core.models.emulator import Emulator

    cfg = InitConfig.for_dataset("tumvi", model="perfect")
    grid, emu, gt = model_grid_for(clean_seq), Emulator(clean_seq, "perfect"), clean_seq.gt
    g_G = np.array([0.0, 0.0, 9.81])
    for t in _window_times(clean_seq, 6):
        win = window.select_window(clean_seq, int(t), cfg)
        tk = win.t_ns
        R = gt.rotation(tk).as_matrix()
        p, v = gt.position(tk), gt.velocity(tk)
        dt = (tk - tk[0]) / NS_PER_S
        R0 = R[0].T
        alpha = np.array(
            [R0 @ (p[i] - p[0] - v[0] * dt[i] + 0.5 * g_G * dt[i] ** 2) for i in range(len(tk))]
        )
        pre = Preintegration(
            dt, R0[None] @ R, alpha, np.zeros_like(alpha), np.zeros(3), np.zeros(3)
        )
        pred = emu.predict(win.images, grid, tk)
        samples = sampling.sample_points(pred, grid, cfg)
        system = linear.build_linear_system(samples, pre, clean_seq.calib, cfg)
        x = linear.solve_system(system, None, 9.81)
        truth = metrics.window_truth(clean_seq, win, pred)
        assert metrics.gravity_error_deg(x[4:], truth.g_I0) < 1e-3
        assert metrics.scale_error_pct(x[0], truth.scale) < 2e-3
        assert metrics.velocity_error_mps(x[1:4], truth.v_I0) < 1e-4


def test_perfect_model_on_room1_bias_truth_and_zero(room1):
    from ffinit_core.models.emulator import Emulator

    model = Emulator(room1, "perfect", cache_frames=128)  # both passes reuse the true depth
    times = _window_times(room1, 20, 2.0, 29.0)
    e_truth = _errors(room1, times, InitConfig.for_dataset("tumvi", bias="truth"), model)
    e_zero = _errors(room1, times, InitConfig.for_dataset("tumvi", bias="zero"), model)
    med_t, med_z = np.median(e_truth, axis=0), np.median(e_zero, axis=0)
    # realistic TUM-VI IMU noise over 0.5 s: measured medians 0.056 deg, 0.0072 m/s, 0.59 %.
    # That is the noise floor of these windows: the same IMU noise without any bias gives
    # 0.054 deg / 0.0073 m/s / 0.60 %, the biases without noise (bias truth) 0.003 deg /
    # 0.015 % (issue 3 asked for 0.05 deg / 0.2 %, below what this IMU noise allows).
    assert med_t[0] < 0.07 and med_t[1] < 0.01 and med_t[2] < 0.8
    # the sample's biases are TUM-VI's residual ones (basalt's calibration, |b_g| 7.6e-5
    # rad/s: 0.002 deg over the window): zero bias adds little to the noise floor
    # (measured medians 0.073 deg / 0.0086 m/s / 0.74 %)
    assert med_t[0] < med_z[0] < 2 * med_t[0] and med_z[2] < 2 * med_t[2]
    # ... and raw-sensor biases would dominate: the same sequence's IMU regenerated without
    # noise and with EuRoC V1_01's biases (|b_g| 0.080 rad/s; the images are shared): zero
    # bias grows > 10x (measured ~2.5 deg, ~38 %), bias truth is exact
    spec = copy.deepcopy(room1.spec)
    spec["imu"]["noise"] = False
    spec["world"] = {"imu.gyro_bias": [-0.00224703, 0.0215352, 0.0770299],
                     "imu.accel_bias": [-0.0180115, 0.0659796, 0.0309774]}  # fmt: skip
    sim = spec_imu(spec, room1.root.parent)
    assert np.array_equal(sim.imu.t_ns, room1.imu.t_ns)
    np.testing.assert_allclose(sim.b_g[0], spec["world"]["imu.gyro_bias"], atol=1e-12)
    biased = copy.copy(room1)
    biased.imu = sim.imu
    biased.gt = dataclasses.replace(room1.gt, b_g=sim.b_g, b_a=sim.b_a)  # its true biases
    b_zero = _errors(biased, times, InitConfig.for_dataset("tumvi", bias="zero"), model)
    b_truth = _errors(biased, times, InitConfig.for_dataset("tumvi", bias="truth"), model)
    med_bz, med_bt = np.median(b_zero, axis=0), np.median(b_truth, axis=0)
    assert med_bz[0] > 10 * med_t[0] and med_bz[2] > 10 * med_t[2], med_bz
    assert med_bt[0] < 0.01 and med_bt[2] < 0.05
    # and the bias-truth error is the noise floor: the same noise samples without biases
    # give the same medians (measured 0.054 deg / 0.0073 m/s / 0.60 %)
    spec["imu"].update(noise=True, initial_bias=False, bias_walk=False)
    spec["world"] = {}
    noisy = copy.copy(room1)
    noisy.imu = spec_imu(spec, room1.root.parent).imu
    n_zero = _errors(noisy, times, InitConfig.for_dataset("tumvi", bias="zero"), model)
    np.testing.assert_allclose(np.median(n_zero, axis=0), med_t, rtol=0.15)


def test_vggt_profile_errors_finite_and_larger_than_perfect(room1):
    times = _window_times(room1, 5, 2.0, 29.0)
    cfg_p = InitConfig.for_dataset("tumvi", model="perfect", bias="truth")
    cfg_v = InitConfig.for_dataset("tumvi", model="vggt", bias="truth")
    e_p, e_v = _errors(room1, times, cfg_p), _errors(room1, times, cfg_v)
    assert np.all(np.isfinite(e_v))
    assert np.all(np.median(e_v, axis=0) > 5 * np.median(e_p, axis=0))


@pytest.mark.shared_data
def test_static_euroc_clip_fails_low_rotation():
    from ffinit_core.io.asl import read_sequence

    seq = read_sequence(STATIC_CLIP)
    cfg = InitConfig.for_dataset("euroc")
    res = initialize(seq, seq.t0_ns + int(1.5 * NS_PER_S), cfg)
    assert not res.success and res.failure.reason == "obs.low_rotation"
    assert res.failure.category == "obs"
    assert res.failure.measured < res.failure.threshold == 5.0
    assert "deg <" in res.failure.message


class Recorder:
    def __init__(self):
        self.stages = []

    def on_stage(self, stage, record):
        self.stages.append((stage, record))


class Broken:
    def on_stage(self, stage, record):
        raise RuntimeError("observer bug")


def test_observers_see_stages_in_order_and_a_broken_one_changes_nothing(clean_seq):
    cfg = InitConfig.for_dataset("tumvi", model="perfect")
    t = int(_window_times(clean_seq, 1, 1.5)[0])
    rec = Recorder()
    res = initialize(clean_seq, t, cfg, observers=(Broken(), rec))
    names = [s for s, _ in rec.stages]
    assert names[-1] == "result" and rec.stages[-1][1] is res
    assert names == sorted(names, key=STAGES.index)
    for stage in (
        "window",
        "preintegration",
        "prediction",
        "samples",
        "linear_system",
        "ransac",
        "linear_solution",
    ):
        assert stage in names
    plain = initialize(clean_seq, t, cfg)
    assert plain.success == res.success
    # stateless and deterministic (to the last bits that memory alignment may change in BLAS)
    assert plain.errors == pytest.approx(res.errors, rel=1e-7)


class RaisingModel:
    name = "raises"

    def key(self):
        return "raises"

    def predict(self, images, camera, t_ns):
        raise RuntimeError("model crashed")


def _assert_failure(res: InitResult, reason: str):
    assert isinstance(res, InitResult) and not res.success
    assert isinstance(res.failure, Failure)
    assert res.failure.category in CATEGORIES
    assert res.failure.reason == reason, res.failure
    assert res.failure.reason.startswith(res.failure.category + ".")
    assert res.failure.message
    out = result_to_json(res)
    assert out["failure"]["reason"] == reason and out["success"] is False


def test_every_failure_path_reports_category_and_reason(clean_seq):
    base = InitConfig.for_dataset("tumvi", model="perfect")
    t = int(_window_times(clean_seq, 1, 1.5)[0])
    seq = clean_seq
    _assert_failure(initialize(seq, seq.t0_ns + int(0.2 * NS_PER_S), base), "obs.window_outside")
    _assert_failure(initialize(seq, t, base.replace(keyframes=30)), "obs.too_few_frames")
    _assert_failure(initialize(seq, t, base.replace(min_rotation_deg=300)), "obs.low_rotation")
    _assert_failure(initialize(seq, t, base.replace(conf_threshold=100)), "obs.too_few_samples")
    _assert_failure(initialize(seq, t, base.replace(keyframes=2)), "lin.rank_deficient")
    _assert_failure(initialize(seq, t, base.replace(ransac_threshold=1e-9)), "lin.ransac_inliers")
    _assert_failure(initialize(seq, t, base.replace(max_linear_residual=1e-12)), "lin.residual")
    _assert_failure(initialize(seq, t, base, model=RaisingModel()), "error.RuntimeError")
    # an IMU gap inside the window
    gap = copy.copy(seq)
    keep = np.abs(seq.imu.t_ns - (t - int(0.2 * NS_PER_S))) > int(0.05 * NS_PER_S)
    gap.imu = ImuData(seq.imu.t_ns[keep], seq.imu.gyro[keep], seq.imu.accel[keep])
    _assert_failure(initialize(gap, t, base), "obs.imu_gap")
    # a keyframe image that is missing on disk
    missing = copy.copy(seq)
    missing.frames = copy.copy(seq.frames)
    missing.frames.image_paths = list(seq.frames.image_paths)
    j = seq.frames.nearest(t)
    missing.frames.image_paths[j] = Path("/nonexistent/frame.png")
    res = initialize(missing, t, base)
    _assert_failure(res, "obs.missing_image")
    assert "/nonexistent/frame.png" in res.failure.message
    # --bias truth on a sequence without bias ground truth
    nobias = copy.copy(seq)
    nobias.gt = copy.copy(seq.gt)
    nobias.gt.b_g = None
    nobias.gt.b_a = None
    _assert_failure(initialize(nobias, t, base.replace(bias="truth")), "error.ConfigError")


def test_every_method_reports_its_stages_in_contract_order(room1):
    t = room1.t0_ns + int(12.5 * NS_PER_S)
    for method in ("ff", "sc", "dongsi"):
        rec = Recorder()
        cfg = InitConfig.for_dataset("tumvi", model="perfect", method=method, bias="truth")
        res = initialize(room1, t, cfg, observers=(rec,))
        names = [s for s, _ in rec.stages]
        assert names == sorted(names, key=STAGES.index) and names[-1] == "result"
        assert res.linear is not None and "linear_solution" in names
        if method == "sc":
            assert "tracks" in names
        if method == "dongsi":  # the continuous tracker over every frame, its own poses
            assert {"frame_tracks", "pose_selection"} <= set(names)
        if method == "dongsi":  # no point map: no prediction, samples, RANSAC
            assert "prediction" not in names and res.truth.scale is None
        assert res.success and res.refined is not None, res.failure
        out = result_to_json(res)
        assert out["refined"]["iterations"] == res.refined.iterations
        # the refined gravity error is the angle between the refined and the true gravity
        # (recomputed here), and small for the perfect model with the true biases
        # (measured: FF 0.09 deg, SC 0.24 deg, Dong-Si 0.19 deg)
        g, g_true = res.refined.g_I0, res.truth.g_I0
        c = g @ g_true / (np.linalg.norm(g) * np.linalg.norm(g_true))
        angle = float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))
        assert out["errors"]["gravity_deg_refined"] == pytest.approx(angle, abs=1e-6)
        assert angle < 0.5, (method, angle)


def test_ransac_on_a_point_map_with_thirty_percent_gross_outliers(room1):
    """Perfect map of room1 with 30 % of its cells pushed to a grossly wrong depth (x0.2-0.5
    or x2-5 along the C0 ray): RANSAC (2 samples per frame, see docs/linear.md) keeps the
    true inliers and the gravity; the plain solve does not."""
    from ffinit_core.camera import model_grid_for
    from ffinit_core.imu import preintegrate_window
    from ffinit_core.init import linear, metrics, ransac, sampling, window
    from ffinit_core.models.emulator import Emulator

    cfg = InitConfig.for_dataset("tumvi", bias="truth", ransac_samples_per_frame=2)
    grid, emu = model_grid_for(room1), Emulator(room1, "perfect")
    rng = np.random.default_rng(0)
    for t in _window_times(room1, 3, 5.0, 25.0):
        win = window.select_window(room1, int(t), cfg)
        b_g, b_a = room1.gt.biases(int(win.t_ns[0]))
        pre = preintegrate_window(room1.imu, win.t_ns, b_g, b_a, room1.calib.imu_noise)
        pred = emu.predict(win.images, grid, win.t_ns)
        bad = rng.random(pred.conf.shape) < 0.3
        f = np.where(
            rng.random(pred.conf.shape) < 0.5,
            rng.uniform(0.2, 0.5, bad.shape),
            rng.uniform(2.0, 5.0, bad.shape),
        ).astype(np.float32)
        pred.points_C0[bad] *= f[bad][:, None]
        samples = sampling.sample_points(pred, grid, cfg)
        is_bad = bad[
            samples.frame, samples.pixel[:, 1].astype(int), samples.pixel[:, 0].astype(int)
        ]
        assert 0.2 < is_bad.mean() < 0.4
        system = linear.build_linear_system(samples, pre, room1.calib, cfg)
        rr = ransac.run_ransac(system, samples, cfg)
        assert not isinstance(rr, Failure)
        assert (rr.inlier_mask & ~is_bad).sum() / (~is_bad).sum() >= 0.95
        truth = metrics.window_truth(room1, win, pred)
        x = linear.solve_system(system, rr.inlier_mask, 9.81)
        x_all = linear.solve_system(system, None, 9.81)
        err = metrics.gravity_error_deg(x[4:], truth.g_I0)
        assert err < 0.5
        assert metrics.gravity_error_deg(x_all[4:], truth.g_I0) > 5 * max(err, 0.05)
