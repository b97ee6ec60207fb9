"""Simulator output: determinism, read-back, rigs against the real calibrations, motion
statistics against TUM-VI room1, scenes around the trajectory, replay fidelity, spec errors."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import ROOM1_GT, SHARED_DATA
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from ffinit_core.errors import ConfigError, DataError
from ffinit_core.io.calib import read_camchain, read_sensor_yaml
from ffinit_core.io.groundtruth import read_groundtruth_csv
from ffinit_core.sim import generate, normalize_spec
from ffinit_core.sim.rigs import get_rig
from ffinit_core.sim.scene import SceneParams, scene_boxes
from ffinit_core.sim.spline import SE3Spline, fit_spline
from ffinit_core.sim.trajectory import VOLUME, handheld, motion_stats, replay

ROOT = Path(__file__).resolve().parents[1]
DATA = SHARED_DATA


def _digest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _spec(**kw) -> dict:
    spec = {"name": "det", "scene": "lowtex", "duration_s": 0.5, "seeds": {"imu": 3, "scene": 3}}
    spec.update(kw)
    return spec


def test_same_spec_gives_identical_bytes(tmp_path):
    a = _digest(generate(_spec(), tmp_path / "a"))
    b = _digest(generate(_spec(), tmp_path / "b", workers=0))
    assert a == b and len(a) > 20  # also independent of the PNG threads
    c = _digest(generate(_spec(seeds={"imu": 4, "scene": 3}), tmp_path / "c"))
    # Another IMU seed changes the IMU (and the biases in the ground truth), not the frames.
    assert c["mav0/imu0/data.csv"] != a["mav0/imu0/data.csv"]
    frames = [k for k in a if k.startswith("mav0/cam0/data/") or k.startswith("mav0/depth0/")]
    assert all(a[k] == c[k] for k in frames)


@pytest.mark.shared_data
def test_written_sequence_reads_back_with_the_real_rig(sim_seq):
    seq = sim_seq()
    assert seq.synthetic and seq.dataset == "tumvi"
    assert len(seq.frames) == 61 and len(seq.imu) == 601
    np.testing.assert_array_equal(np.diff(seq.imu.t_ns), 5_000_000)
    np.testing.assert_array_equal(seq.frames.t_ns, seq.imu.t_ns[::10])  # 20 Hz on IMU times
    img, depth = seq.frames.load_image(0), seq.frames.load_depth(0)
    assert img.shape == depth.shape == (512, 512) and img.dtype == np.uint8
    assert img.std() > 10 and np.median(depth[depth > 0]) > 0.5
    kalibr = read_camchain(DATA / "calib" / "tumvi_512_camchain-imucam.yaml")
    np.testing.assert_allclose(seq.calib.T_I_C, kalibr.T_I_C, atol=1e-12)
    np.testing.assert_allclose(seq.calib.camera.intrinsics, kalibr.camera.intrinsics, atol=1e-9)
    np.testing.assert_allclose(seq.calib.camera.distortion, kalibr.camera.distortion, atol=1e-12)
    assert seq.calib.camera.model == "equidistant"
    assert seq.spec == normalize_spec(seq.spec)
    q = seq.gt.q_G_I
    assert np.all(np.sum(q[1:] * q[:-1], axis=1) > 0)  # one quaternion hemisphere
    # The biases of the ground truth are the ones in the IMU: the TUM-VI residual biases
    # (basalt's calibration, registry imu.gyro_bias), walked: < 1e-3 rad/s after seconds.
    assert np.abs(seq.gt.b_g[0] - [-7.4038e-05, 2.4091e-06, -1.8477e-05]).max() < 1e-8
    assert np.abs(seq.gt.b_g).max() < 1e-3


@pytest.mark.shared_data
def test_euroc_rig_is_the_real_cam0():
    real = read_sensor_yaml(DATA / "euroc_v101_static" / "mav0" / "cam0" / "sensor.yaml")
    rig = get_rig("euroc")
    np.testing.assert_allclose(rig.T_I_C, real.T_I_C, atol=1e-12)
    np.testing.assert_allclose(rig.camera.intrinsics, real.camera.intrinsics)
    np.testing.assert_allclose(rig.camera.distortion, real.camera.distortion)
    assert (rig.camera.width, rig.camera.height, rig.camera.model) == (752, 480, "pinhole-radtan")


def test_handheld_motion_has_room1_statistics():
    """../shared/data/README.md: 1.06 m/s, 76 deg/s, 32 deg and 0.50 m per 0.5 s (medians),
    a 3.7 x 2.6 x 1.0 m volume."""
    R_I_C = get_rig("tumvi").T_I_C[:3, :3]
    stats = [motion_stats(handheld(seed, 60.0, R_I_C), 0.0, 60.0) for seed in range(4)]
    speed = np.mean([s["mean_speed"] for s in stats])
    rate = np.mean([s["mean_rate_deg"] for s in stats])
    rot = np.mean([s["median_rot_05_deg"] for s in stats])
    travel = np.mean([s["median_travel_05"] for s in stats])
    assert 0.9 < speed < 1.25, speed
    assert 60 < rate < 95, rate
    assert 20 < rot < 35, rot
    assert 0.35 < travel < 0.65, travel
    for s in stats:
        ext = np.array(s["extent"])
        assert np.all(ext <= VOLUME + 1e-9) and np.all(ext >= 0.6 * VOLUME), ext


def test_handheld_camera_looks_at_the_walls(sim_seq):
    """Optical axis near horizontal, walls 1-4 m ahead (DESIGN §8 handheld motion)."""
    seq = sim_seq()
    R = Rotation.from_quat(seq.gt.q_G_I[::10]).as_matrix() @ seq.calib.T_I_C[:3, :3]
    elevation = np.degrees(np.arcsin(R[:, 2, 2]))  # z of the optical axis in G
    assert np.percentile(np.abs(elevation), 90) < 30
    centre = [seq.frames.load_depth(i)[248:264, 248:264].mean() for i in range(len(seq.frames))]
    assert 1.0 < np.percentile(centre, 10) and np.percentile(centre, 90) < 4.5


@pytest.mark.shared_data
@pytest.mark.parametrize("kind", ["room", "repetitive", "lowtex"])
def test_scene_encloses_the_trajectory(kind):
    R_I_C = get_rig("tumvi").T_I_C[:3, :3]
    for spl in (handheld(2, 20.0, R_I_C), replay(ROOM1_GT, 60.0, 20.0)):
        p = spl.position(np.arange(0.0, 20.0, 0.01))
        boxes = scene_boxes(kind, p.min(0), p.max(0), seed=1)
        room = boxes[0]
        assert room.inside
        assert np.all(p - room.lo >= 1.0) and np.all(room.hi - p >= 1.0)  # walls >= 1 m away
        for box in boxes[1:]:
            gap = np.maximum(np.maximum(box.lo - p, p - box.hi), 0.0)
            assert np.all(np.linalg.norm(gap, axis=1) >= SceneParams().clearance_m - 1e-9)


def test_outdoor_buildings_stand_6_m_off_and_the_ground_below():
    p = handheld(5, 20.0, get_rig("tumvi").T_I_C[:3, :3]).position(np.arange(0.0, 20.0, 0.01))
    ground, *buildings = scene_boxes("outdoor", p.min(0), p.max(0), seed=5)
    assert ground.hi[2] == pytest.approx(p[:, 2].min() - 1.5)
    assert np.all(ground.lo[:2] < p.min(0)[:2] - 40) and np.all(ground.hi[:2] > p.max(0)[:2] + 40)
    for b in buildings:
        gap = np.maximum(np.maximum(b.lo[:2] - p[:, :2], p[:, :2] - b.hi[:2]), 0.0)
        assert np.linalg.norm(gap, axis=1).min() >= 6.0
        assert np.all(b.lo[:2] > ground.lo[:2]) and np.all(b.hi[:2] < ground.hi[:2])


@pytest.mark.shared_data
def test_replay_follows_the_real_motion_capture():
    gt = read_groundtruth_csv(ROOM1_GT)
    t = (gt.t_ns - gt.t_ns[0]) / 1e9
    spl = replay(ROOM1_GT, 30.0, 10.0)
    m = (t >= 30.0) & (t <= 40.0)
    dp = np.linalg.norm(spl.position(t[m] - 30.0) - gt.p_G_I[m], axis=1)
    dr = np.degrees((spl.rotation(t[m] - 30.0).inv() * Rotation.from_quat(gt.q_G_I[m])).magnitude())
    assert np.median(dp) < 1e-3 and np.percentile(dp, 95) < 3e-3
    assert np.median(dr) < 0.3 and np.percentile(dr, 95) < 1.0


@pytest.mark.shared_data
def test_shipped_room1_motion_is_the_real_one():
    """The sample's stored slice (40 Hz) replays the same motion as the full real file."""
    ours = replay(ROOT / "sample_data" / "room1" / "room1_motion.csv", 1.0, 30.0)
    real = replay(ROOM1_GT, 30.0, 30.0)
    ts = np.arange(0.0, 30.0, 0.01)
    dp = np.linalg.norm(ours.position(ts) - real.position(ts), axis=1)
    dr = np.degrees((ours.rotation(ts).inv() * real.rotation(ts)).magnitude())
    assert np.median(dp) < 1e-3 and np.median(dr) < 0.2


def test_spline_derivatives_are_the_derivatives():
    rng = np.random.default_rng(0)
    spl = SE3Spline(
        0.0, 0.1, Rotation.from_rotvec(rng.normal(size=(9, 3))), rng.normal(size=(9, 3))
    )
    t, h = np.linspace(0.01, 0.59, 40), 1e-6
    w_num = (spl.rotation(t - h).inv() * spl.rotation(t + h)).as_rotvec() / (2 * h)
    np.testing.assert_allclose(spl.omega_body(t), w_num, atol=1e-7)
    v_num = (spl.position(t + h) - spl.position(t - h)) / (2 * h)
    np.testing.assert_allclose(spl.velocity(t), v_num, atol=1e-7)
    a_num = (spl.velocity(t + h) - spl.velocity(t - h)) / (2 * h)
    np.testing.assert_allclose(spl.acceleration(t), a_num, atol=1e-6)


def test_spline_fit_recovers_a_known_spline():
    rng = np.random.default_rng(1)
    true = SE3Spline(
        0.0, 0.15, Rotation.from_rotvec(0.3 * rng.normal(size=(12, 3))), rng.normal(size=(12, 3))
    )
    ts = np.linspace(0.0, true.t_end_s, 400)
    fit = fit_spline(ts, true.rotation(ts), true.position(ts), 0.15, smooth=1e-9)
    np.testing.assert_allclose(fit.position(ts), true.position(ts), atol=1e-6)
    assert (fit.rotation(ts).inv() * true.rotation(ts)).magnitude().max() < 1e-8


@pytest.mark.parametrize(
    "bad, name",
    [
        ({"scene": "forest"}, "scene"),
        ({"rig": "kitti"}, "rig"),
        ({"duration_s": "long"}, "duration_s"),
        ({"duration_s": 0.1}, "duration_s"),
        ({"colour": 1}, "spec"),
        ({"imu": {"noise": "yes"}}, "imu.noise"),
        ({"imu": {"bias_scale": 0.9}}, "imu.bias_scale"),  # gone: the registry's biases
        ({"world": {"imu.gyro_bias": 0.01}}, "imu.gyro_bias"),  # a vector of 3
        ({"world": {"imu.no_such": 1.0}}, "imu.no_such"),
        ({"world": {"image.light": 2.0}}, "world.image.light"),  # the image section's
        ({"calib_error": "yes"}, "calib_error"),
        ({"seeds": {"imu": -1}}, "seeds.imu"),
        ({"trajectory": {"type": "replay"}}, "trajectory"),
        ({"trajectory": {"type": "orbit"}}, "trajectory.type"),
    ],
)
def test_bad_spec_names_the_parameter(bad, name):
    with pytest.raises(ConfigError) as err:
        normalize_spec(bad)
    assert err.value.name == name


@pytest.mark.shared_data
def test_replay_beyond_the_file_or_missing_file_is_a_data_error(tmp_path):
    with pytest.raises(DataError, match="covering"):
        generate(
            {"duration_s": 500.0, "trajectory": {"type": "replay", "gt_file": str(ROOM1_GT)}},
            tmp_path / "x",
        )
    with pytest.raises(DataError, match="nothere.csv"):
        generate({"trajectory": {"type": "replay", "gt_file": "nothere.csv"}}, tmp_path / "y")
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


@given(
    scene=st.sampled_from(["room", "lowtex", "repetitive", "outdoor"]),
    rig=st.sampled_from(["tumvi", "euroc"]),
    duration=st.floats(0.5, 600.0),
    seeds=st.tuples(st.integers(0, 2**31), st.integers(0, 2**31), st.integers(0, 2**31)),
    flags=st.tuples(st.booleans(), st.booleans(), st.booleans()),
)
@settings(max_examples=40, deadline=None)
def test_normalized_specs_are_fixed_points(scene, rig, duration, seeds, flags):
    """spec.yaml holds the normalized spec; normalizing it again must change nothing, or a
    sample's hash (and its cached render) would not survive a round trip."""
    spec = {
        "scene": scene,
        "rig": rig,
        "duration_s": duration,
        "trajectory": {"type": "handheld", "seed": seeds[0]},
        "imu": dict(zip(("noise", "initial_bias", "bias_walk"), flags, strict=True)),
        "seeds": {"imu": seeds[1], "scene": seeds[2]},
    }
    once = normalize_spec(spec)
    assert normalize_spec(yaml.safe_load(yaml.safe_dump(once))) == once
    assert once["seeds"]["motion"] == seeds[0] == once["trajectory"]["seed"]
