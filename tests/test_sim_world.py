"""The paper's conditions as samples, and the emulator's errors that follow the image.

Short pieces of the shipped specs are rendered here (the full-length renders are benchmarks):
- KLT keeps fewer tracks in the degraded printer room than in the structured office (the
  paper's self-collected table: 50-60 features per frame in the degraded scenes);
- on open sky (outdoor_04) the emulated model lets sky pass the confidence threshold at the
  rate its profile sets (the paper's open-sky failure);
- a blurred frame gets a larger pose error than the same frame rendered sharp, by the
  closed form of the profile (the camera's rotation during the exposure / sqrt(12)).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from ffinit_core.camera import model_grid_for
from ffinit_core.io.asl import read_sequence
from ffinit_core.models.emulator import Emulator
from ffinit_core.models.profiles import PROFILES
from ffinit_core.sim import generate, load_spec, normalize_spec
from ffinit_core.sim.imaging import read_records

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_data"
TWINS = ("twin_room1", "twin_room2", "twin_room3", "twin_V1_01", "twin_V1_02", "twin_V1_03")
DEGRADED = (
    "office_01", "office_02", "printer_01", "printer_02", "lift_01", "lift_02",
    "outdoor_01", "outdoor_02", "outdoor_03", "outdoor_04",
)  # fmt: skip


def _piece(tmp_path_factory, name: str, duration_s: float, **changes) -> Path:
    """duration_s of the sample `name` rendered into a temporary folder (spec changes
    applied to its top-level keys / image section)."""
    spec = load_spec(SAMPLES / name / "spec.yaml")
    spec["duration_s"] = duration_s
    for key, val in changes.items():
        spec[key] = {**spec.get(key, {}), **val} if isinstance(val, dict) else val
    out = tmp_path_factory.mktemp("piece") / name
    return generate(spec, out, base_dir=SAMPLES / name)


def klt_track_counts(seq, times_s) -> list[int]:
    """Tracks the pipeline's KLT (ffinit_core/features/klt.py) keeps over 5 keyframes
    0.125 s apart on the model grid, for windows starting at times_s after the first
    frame. Called through this helper so that a change of its signature is one edit here."""
    from ffinit_core.features.klt import track_klt
    from ffinit_core.options import resolve_config

    grid, raw = model_grid_for(seq), seq.calib.camera
    config = resolve_config(seq.dataset).klt
    counts = []
    for t in times_s:
        idx = [seq.frames.nearest(seq.t0_ns + int((t + 0.125 * k) * 1e9)) for k in range(5)]
        images = np.stack([grid.remap(seq.frames.load_image(i), raw) for i in idx])
        counts.append(track_klt(images, config).num_tracks)
    return counts


def test_every_sample_spec_is_valid_and_says_what_it_mirrors():
    rows = (SAMPLES / "README.md").read_text()
    for name in TWINS + DEGRADED:
        spec = normalize_spec(load_spec(SAMPLES / name / "spec.yaml"))
        assert spec["name"] == name and spec["image"]["enabled"], name
        readme = (SAMPLES / name / "README.md").read_text()
        assert "synthetic" in readme and f"| {name} |" in rows, name
    for name in TWINS:
        traj = normalize_spec(load_spec(SAMPLES / name / "spec.yaml"))["trajectory"]
        assert traj["type"] == "replay" and traj["gt_file"].startswith("../../../shared/data/")
    for name in DEGRADED:
        spec = normalize_spec(load_spec(SAMPLES / name / "spec.yaml"))
        assert spec["rig"] == "d455" and spec["trajectory"]["type"] == "figure_eight"
        assert spec["duration_s"] == 25.0  # the paper's ~25 s sequences
    # the samples the tests and the calibration use keep their noise-free images
    for name in ("room1", "lowtex", "outdoor"):
        assert not normalize_spec(load_spec(SAMPLES / name / "spec.yaml"))["image"]["enabled"]


def test_full_length_twins_fit_in_their_ground_truth():
    """A twin replays [start, start + duration] of its real file: that span must exist."""
    from ffinit_core.io.groundtruth import read_groundtruth_csv

    for name in TWINS:
        spec = normalize_spec(load_spec(SAMPLES / name / "spec.yaml"))
        gt_file = SAMPLES / name / spec["trajectory"]["gt_file"]
        if not gt_file.is_file():
            pytest.skip(f"{gt_file} not here")
        gt = read_groundtruth_csv(gt_file)
        length = (gt.t_ns[-1] - gt.t_ns[0]) / 1e9
        end = spec["trajectory"]["start_s"] + spec["duration_s"]
        assert end <= length and end > length - 2.5, name  # full length, to ~2 s


def test_klt_keeps_fewer_tracks_in_the_printer_room_than_in_the_office(tmp_path_factory):
    office = read_sequence(_piece(tmp_path_factory, "office_01", 1.6))
    printer = read_sequence(_piece(tmp_path_factory, "printer_01", 1.6))
    times = [0.0, 0.5, 1.0]
    n_office, n_printer = klt_track_counts(office, times), klt_track_counts(printer, times)
    # office_01 keeps ~170 of 200; printer_01 ~50 (the paper: 50-60 features per frame)
    assert np.mean(n_printer) < 0.6 * np.mean(n_office), (n_printer, n_office)
    assert max(n_printer) < min(n_office)


def _grid_sky(seq, grid, i: int) -> np.ndarray:
    """Grid cells looking at sky in frame i, from the rendered depth (0 = no surface), away
    from the skyline (eroded 3 px) and inside the raw image."""
    none = (seq.frames.load_depth(i) == 0).astype(np.uint8)
    sky = grid.remap(none, seq.calib.camera, cv2.INTER_NEAREST) > 0
    sky = cv2.erode(sky.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    return sky & np.asarray(grid.valid_mask(seq.calib.camera))


def test_open_sky_passes_the_confidence_threshold_at_the_profile_rate(tmp_path_factory):
    seq = read_sequence(_piece(tmp_path_factory, "outdoor_04", 1.0))
    grid = model_grid_for(seq)
    idx = [0, 8, 16, 24]
    images = np.stack([grid.remap(seq.frames.load_image(i), seq.calib.camera) for i in idx])
    pred = Emulator(seq, "vggt").predict(images, grid, seq.frames.t_ns[idx])
    rate = PROFILES["vggt"].sky_pass_rate
    for k, i in enumerate(idx):
        sky = _grid_sky(seq, grid, i)
        assert sky.mean() > 0.5  # mostly sky
        for threshold in (1.1, 1.2):  # the TUM-VI and EuRoC thresholds
            assert np.mean(pred.conf[k][sky] >= threshold) == pytest.approx(rate, abs=0.02)
        # the passing sky has a finite depth beyond all the scene: wrong, and confident
        z = pred.points_C0[k][sky & (pred.conf[k] >= 1.1)][:, 2]
        assert z.size and np.all(np.isfinite(z))
    off = Emulator(seq, "vggt", overrides={"sky_pass_rate": 0.0}).predict(
        images, grid, seq.frames.t_ns[idx]
    )
    assert np.mean(off.conf[0][_grid_sky(seq, grid, 0)] >= 1.1) == 0.0


@pytest.fixture(scope="module")
def v103(tmp_path_factory):
    """1 s of the V1_03 twin in its fast part (40 s in), rendered noise-free with and
    without blur: {"blur": Sequence, "sharp": Sequence}."""
    spec = load_spec(SAMPLES / "twin_V1_03" / "spec.yaml")
    if not (SAMPLES / "twin_V1_03" / spec["trajectory"]["gt_file"]).is_file():
        pytest.skip("EuRoC ground truth not here")
    out = {}
    for name, image in (("blur", {"noise": False}), ("sharp", {"noise": False, "blur": False})):
        out[name] = read_sequence(
            _piece(tmp_path_factory, "twin_V1_03", 1.0, image=image, trajectory={"start_s": 40.0})
        )
    return out


def _rotation_errors(pred, perfect, frames) -> np.ndarray:
    """Angle [deg] of the rotation aligning each frame's points with the perfect points
    (Kabsch on the cells both keep): the frame's pose error, since the points of a frame
    are its perfect points rotated about its camera centre and shifted."""
    out = []
    for i in frames:
        ok = (pred.conf[i] > 0) & (perfect.conf[i] > 0)
        P = pred.points_C0[i][ok].astype(float) * pred.meta["true_scale"]
        Q = perfect.points_C0[i][ok].astype(float) * perfect.meta["true_scale"]
        P, Q = P - P.mean(0), Q - Q.mean(0)
        U, _, Vt = np.linalg.svd(Q.T @ P)
        d = np.sign(np.linalg.det(U @ Vt))
        R = U @ np.diag([1, 1, d]) @ Vt
        out.append(np.degrees(Rotation.from_matrix(R).magnitude()))
    return np.array(out)


def test_a_blurred_frame_gets_a_larger_pose_error_than_the_same_frame_sharp(v103):
    """The same 1 s of EuRoC V1_03 (fast motion) rendered with and without blur; the same
    emulator seed, so the same random draws: each frame's rotation error grows from
    pose_rot_deg to hypot(pose_rot_deg, gain * (rotation during the exposure) / sqrt(12)).
    The map errors along the rays and the window's drift are switched off to read the
    per-frame pose error alone."""
    blur, sharp = v103["blur"], v103["sharp"]
    grid = model_grid_for(blur)
    idx = [2, 5, 8, 11, 14]
    t = blur.frames.t_ns[idx]
    only_pose = {"depth_smooth": 0.0, "depth_noise": 0.0, "focal_err": 0.0,
                 "drift_rot_deg": 0.0, "drift_quad_rel": 0.0}  # fmt: skip
    errs = {}
    for name, seq in (("blur", blur), ("sharp", sharp)):
        images = np.stack([grid.remap(seq.frames.load_image(i), seq.calib.camera) for i in idx])
        pred = Emulator(seq, "vggt", seed=3, overrides=only_pose).predict(images, grid, t)
        perfect = Emulator(seq, "perfect").predict(images, grid, t)
        errs[name] = _rotation_errors(pred, perfect, range(1, 5))
    assert np.all(errs["blur"] > errs["sharp"]), errs
    # the closed form: the camera's rotation over each frame's exposure, from the truth
    rec = read_records(blur.root / "mav0")
    assert np.all(rec["blur_px"][idx] > 1.0) and rec["blur_px"][idx].mean() > 3.0  # V1_03
    base = PROFILES["vggt"].pose_rot_deg
    for k, i in enumerate(idx[1:]):
        half = int(rec["exposure_s"][i] * 0.5e9)
        R = [blur.gt.rotation(blur.frames.t_ns[i] + s * half) for s in (-1, 1)]
        during = np.degrees((R[0].inv() * R[1]).magnitude())  # body = camera rotation angle
        ratio = np.hypot(base, PROFILES["vggt"].blur_pose_gain * during / np.sqrt(12)) / base
        assert errs["blur"][k] / errs["sharp"][k] == pytest.approx(ratio, rel=0.02)


def test_blur_raises_the_depth_error_by_the_profile_factor(v103):
    """Without images (texture 1) the fine depth noise of a frame is depth_noise x
    (1 + blur / blur_depth_px): the same draws on the blurred and the sharp render."""
    blur, sharp = v103["blur"], v103["sharp"]
    grid = model_grid_for(blur)
    idx = [4, 9]
    t = blur.frames.t_ns[idx]
    only_noise = {"depth_smooth": 0.0, "pose_rot_deg": 0.0, "pose_trans_rel": 0.0,
                  "focal_err": 0.0, "blur_pose_gain": 0.0, "drift_rot_deg": 0.0,
                  "drift_quad_rel": 0.0}  # fmt: skip
    # camera centres of the keyframes in C0 (metric), from the ground truth
    R_G_I, p_G_I = blur.gt.rotation(t).as_matrix(), blur.gt.position(t)
    R_G_C, p_G_C = R_G_I @ blur.calib.R_I_C, p_G_I + R_G_I @ blur.calib.p_I_C
    centres = (p_G_C - p_G_C[0]) @ R_G_C[0]
    rel = {}
    for name, seq in (("blur", blur), ("sharp", sharp)):
        pred = Emulator(seq, "vggt", seed=1, overrides=only_noise).predict(None, grid, t)
        perfect = Emulator(seq, "perfect").predict(None, grid, t)
        rel[name] = []
        for k in range(len(idx)):  # distance along each cell's ray, predicted / true
            ok = (perfect.conf[k] > 0) & (pred.conf[k] > 0)
            d = np.linalg.norm(pred.points_C0[k][ok] * pred.meta["true_scale"] - centres[k], axis=1)
            d0 = np.linalg.norm(
                perfect.points_C0[k][ok] * perfect.meta["true_scale"] - centres[k], axis=1
            )
            rel[name].append(np.std(d / d0 - 1.0))
    blur_px = read_records(blur.root / "mav0")["blur_px"][idx]
    want = 1.0 + blur_px / PROFILES["vggt"].blur_depth_px
    np.testing.assert_allclose(np.array(rel["blur"]) / np.array(rel["sharp"]), want, rtol=0.02)


def test_figure_eight_is_a_lemniscate_facing_the_camera():
    """lateral = W/2 sin s, vertical = H/2 sin 2s: the vertical extent is H and the vertical
    motion runs at twice the lateral frequency; the optical axis is pitched by pitch_deg."""
    from ffinit_core.sim.rigs import get_rig
    from ffinit_core.sim.trajectory import figure_eight

    rig = get_rig("d455")
    spl = figure_eight(7, 25.0, rig.T_I_C[:3, :3], (0.6, 0.3), 4.0, 10.0, 25.0)
    t = np.arange(0.0, 25.0, 0.01)
    p = spl.position(t)
    assert np.ptp(p[:, 2]) == pytest.approx(0.3, abs=0.01)  # H, plus mm of tremor
    horiz = p[:, :2] - p[:, :2].mean(0)
    lateral = horiz @ np.linalg.svd(horiz, full_matrices=False)[2][0]

    def peak_hz(x: np.ndarray) -> float:  # zero-padded spectrum, above the slow drift
        freq = np.fft.rfftfreq(2**16, 0.01)
        amp = np.abs(np.fft.rfft(x - x.mean(), 2**16)) * (freq > 0.1)
        return float(freq[np.argmax(amp)])

    f_lat, f_z = peak_hz(lateral), peak_hz(p[:, 2])
    assert f_z / f_lat == pytest.approx(2.0, rel=0.05)
    assert 1 / f_lat == pytest.approx(4.0, rel=0.15)  # the period, +-10 % seeded
    z_C = (spl.rotation(t).as_matrix() @ rig.T_I_C[:3, :3])[:, :, 2]  # optical axis in G
    assert np.degrees(np.arcsin(z_C[:, 2])).mean() == pytest.approx(10.0, abs=1.0)


def test_d455_frames_are_at_30_hz_off_the_imu_grid(tmp_path_factory):
    seq = read_sequence(_piece(tmp_path_factory, "lift_01", 0.5))
    dt = np.diff(seq.frames.t_ns)
    assert set(dt.tolist()) <= {33_333_333, 33_333_334} and len(seq.frames) == 16
    assert seq.calib.camera.model == "pinhole" and seq.calib.camera.width == 640
    rec = read_records(seq.root / "mav0")
    assert np.array_equal(rec["t_ns"], seq.frames.t_ns)
    assert np.all(rec["exposure_s"] <= 1 / 30)


def test_calibration_error_renders_the_true_camera_and_the_emulator_sees_it(tmp_path_factory):
    """With calib_error the estimator's sensor.yaml keeps the nominal calibration; the world
    renders the true one, OpenVINS rs_d455's Kalibr result for a D455 (camera-IMU rotation
    0.478 deg from the axis-aligned design, image time = stamp + 2.524 ms), written to
    world_calibration.yaml; the emulator's camera poses are the true ones (so its maps are
    what the images show), 0.478 deg off the nominal."""
    on = read_sequence(_piece(tmp_path_factory, "lift_01", 1.0, calib_error=True))
    off = read_sequence(_piece(tmp_path_factory, "lift_01", 1.0, calib_error=False))
    np.testing.assert_array_equal(on.calib.T_I_C, off.calib.T_I_C)  # the nominal one
    world = (on.root / "mav0" / "cam0" / "world_calibration.yaml").read_text()
    assert not (off.root / "mav0" / "cam0" / "world_calibration.yaml").exists()
    data = yaml.safe_load(world)
    assert data["time_offset_s"] == pytest.approx(0.002524377913673846, rel=1e-12)
    T = np.array(data["T_I_C"]).reshape(4, 4)
    dR = Rotation.from_matrix(on.calib.T_I_C[:3, :3].T @ T[:3, :3])
    assert np.degrees(dR.magnitude()) == pytest.approx(0.4782, abs=1e-3)
    t = on.frames.t_ns[[0, 10, 20]]
    emu = Emulator(on, "perfect")
    R_rel, _ = emu._relative_poses(t)
    # the truth: ground truth at the true image times, the true camera-IMU rotation
    R_G_C = on.gt.rotation(t + 2_524_378).as_matrix() @ T[:3, :3]
    np.testing.assert_allclose(R_rel, R_G_C[0].T @ R_G_C, atol=1e-9)
    R_nom, _ = Emulator(off, "perfect")._relative_poses(t)
    assert np.degrees(Rotation.from_matrix(R_nom[2].T @ R_rel[2]).magnitude()) > 0.01
    # the images are the true camera's
    assert not np.array_equal(on.frames.load_image(5), off.frames.load_image(5))


@pytest.mark.shared_data
def test_a_bias_the_spec_sets_replaces_the_ground_truths_on_a_euroc_twin(tmp_path_factory):
    """A EuRoC twin's IMU carries its ground-truth file's biases; a bias the spec's world
    sets (the regime map's bias sweep) replaces them, the other one stays the file's. Truth:
    the file's b_w / b_a columns at the piece's first IMU time (walk off, noise off)."""
    from ffinit_core.io.groundtruth import read_groundtruth_csv

    spec = load_spec(SAMPLES / "twin_V1_01" / "spec.yaml")
    gt_file = SAMPLES / "twin_V1_01" / spec["trajectory"]["gt_file"]
    if not gt_file.is_file():
        pytest.skip("EuRoC ground truth not here")
    imu = {"noise": False, "initial_bias": True, "bias_walk": False}
    kw = dict(image={"enabled": False}, imu=imu)
    plain = read_sequence(_piece(tmp_path_factory, "twin_V1_01", 0.5, **kw))
    level = [0.0, 0.0, 0.3]
    swept = read_sequence(_piece(tmp_path_factory, "twin_V1_01", 0.5, **kw,
                                 world={"imu.gyro_bias": level}))  # fmt: skip
    real = read_groundtruth_csv(gt_file)
    i = int(np.searchsorted(real.t_ns, plain.gt.t_ns[0]))
    assert np.abs(real.b_g[i]).max() > 0.01  # the file's bias is not the level's
    np.testing.assert_allclose(plain.gt.b_g[0], real.b_g[i], atol=2e-4)
    np.testing.assert_allclose(swept.gt.b_g, np.tile(level, (len(swept.gt.t_ns), 1)), atol=1e-12)
    np.testing.assert_allclose(swept.gt.b_a, plain.gt.b_a, atol=1e-12)
