"""Readers against real data (../shared/data) and small constructed folders."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_io_helpers import EUROC_CLIP, SHARED, TUMVI_CAMCHAIN, write_asl

from ffinit_core.io.asl import read_sequence
from ffinit_core.io.calib import invert_T, read_calibration, read_camchain, read_sensor_yaml
from ffinit_core.io.groundtruth import read_groundtruth_csv

EUROC_T_BS = np.array(
    [
        [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975],
        [0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768],
        [-0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949],
        [0.0, 0.0, 0.0, 1.0],
    ]
)


@pytest.fixture(scope="module")
def euroc():
    return read_sequence(EUROC_CLIP)


@pytest.mark.shared_data
def test_euroc_clip_counts_and_rates(euroc):
    assert len(euroc.frames) == 40
    assert np.median(np.diff(euroc.frames.t_ns)) / 1e9 == pytest.approx(0.05, abs=1e-4)
    assert 380 <= len(euroc.imu) <= 420
    assert np.median(np.diff(euroc.imu.t_ns)) / 1e9 == pytest.approx(0.005, abs=1e-5)
    assert euroc.dataset == "euroc" and not euroc.synthetic
    assert euroc.frames.load_image(0).shape == (480, 752)
    assert euroc.frames.image_paths[0].name == "1403715273262142976.png"


@pytest.mark.shared_data
def test_euroc_calibration_T_BS_is_T_I_C(euroc):
    calib = euroc.calib
    np.testing.assert_allclose(calib.T_I_C, EUROC_T_BS, atol=1e-12)
    assert "T_BS" in calib.source and "used as is" in calib.source
    cam = calib.camera
    assert cam.model == "pinhole-radtan" and (cam.width, cam.height) == (752, 480)
    np.testing.assert_allclose(cam.intrinsics, [458.654, 457.296, 367.215, 248.375])
    np.testing.assert_allclose(
        cam.distortion, [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
    )
    assert calib.imu_noise.gyro_noise == pytest.approx(1.6968e-4)
    assert calib.imu_noise.accel_walk == pytest.approx(3.0e-3)
    assert calib.camera_rate_hz == 20.0


@pytest.mark.shared_data
def test_euroc_groundtruth_columns(euroc):
    gt = euroc.gt
    assert len(gt) == 42
    # First data row of the file: p, q(w,x,y,z), v, b_g, b_a.
    np.testing.assert_allclose(gt.p_G_I[0], [0.878895, 2.1834, 0.948427])
    q = np.array([-0.824237, -0.106942, -0.551702, 0.069433])
    np.testing.assert_allclose(gt.q_G_I[0], q / np.linalg.norm(q), atol=1e-12)
    np.testing.assert_allclose(gt.v_G_I[0], [0.00157587, 0.00179383, -0.00231615])
    np.testing.assert_allclose(gt.b_g[0], [-0.00224703, 0.0215352, 0.0770299])
    np.testing.assert_allclose(gt.b_a[0], [-0.0180115, 0.0659796, 0.0309774])


@pytest.mark.shared_data
def test_euroc_standing_still(euroc):
    """The drone stands on the floor: |a| = g, gyro = its bias, and the gt orientation
    (quaternions converted to x,y,z,w) rotates the specific force onto +z of G."""
    imu, gt = euroc.imu, euroc.gt
    assert np.linalg.norm(imu.accel, axis=1).mean() == pytest.approx(9.81, abs=0.05)
    b_g, b_a = gt.biases(imu.t_ns)
    # Raw gyro mean is 0.081 rad/s: the ADIS bias; minus the gt bias it is at rest.
    assert np.linalg.norm(imu.gyro.mean(0) - b_g.mean(0)) < 0.01
    a_G = gt.rotation(imu.t_ns).apply(imu.accel - b_a).mean(0)
    assert np.linalg.norm(a_G[:2]) < 0.1
    assert a_G[2] == pytest.approx(9.81, abs=0.05)


@pytest.mark.shared_data
def test_mav0_itself_reads_the_same(euroc):
    seq = read_sequence(EUROC_CLIP / "mav0")
    np.testing.assert_array_equal(seq.imu.accel, euroc.imu.accel)
    assert seq.name == "euroc_v101_static"


@pytest.mark.shared_data
def test_tumvi_camchain_parses_and_inverts():
    calib = read_camchain(TUMVI_CAMCHAIN)
    cam = calib.camera
    assert cam.model == "equidistant" and (cam.width, cam.height) == (512, 512)
    np.testing.assert_allclose(cam.intrinsics, [190.978, 190.973, 254.932, 256.897], atol=1e-3)
    np.testing.assert_allclose(cam.distortion, [0.003482, 0.000715, -0.002053, 0.000203], atol=1e-6)
    T_cam_imu = np.array(
        [
            [-0.9995250378696743, 0.029615343885863205, -0.008522328211654736, 0.04727988224914392],
            [
                0.0075019185074052044,
                -0.03439736061393144,
                -0.9993800792498829,
                -0.047443232143367084,
            ],
            [-0.02989013031643309, -0.998969345370175, 0.03415885127385616, -0.0681999605066297],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )
    np.testing.assert_allclose(calib.T_I_C @ T_cam_imu, np.eye(4), atol=1e-12)
    assert "T_cam_imu" in calib.source and "inverted" in calib.source
    # Noise from the comment of the file (Kalibr imu.yaml values).
    assert calib.imu_noise.accel_noise == pytest.approx(0.0028)
    assert calib.imu_noise.gyro_walk == pytest.approx(2.2e-5)


@pytest.mark.shared_data
def test_kalibr_and_euroc_flavours_agree(tmp_path):
    """One transform written in both directions reads back as the same T_I_C."""
    T_cam_imu = invert_T(EUROC_T_BS)
    rows = "\n".join(f"  - [{', '.join(repr(float(x)) for x in r)}]" for r in T_cam_imu)
    (tmp_path / "chain.yaml").write_text(
        "cam0:\n  T_cam_imu:\n" + rows + "\n  camera_model: pinhole\n"
        "  distortion_model: radtan\n"
        "  distortion_coeffs: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]\n"
        "  intrinsics: [458.654, 457.296, 367.215, 248.375]\n  resolution: [752, 480]\n"
    )
    kalibr = read_calibration(tmp_path / "chain.yaml")
    euroc = read_sensor_yaml(EUROC_CLIP / "mav0" / "cam0" / "sensor.yaml")
    np.testing.assert_allclose(kalibr.T_I_C, euroc.T_I_C, atol=1e-12)
    assert kalibr.camera.key() == euroc.camera.key()


def test_opencv_flavour(tmp_path):
    R = Rotation.from_euler("xyz", [10, -20, 30], degrees=True).as_matrix()
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, [0.1, -0.2, 0.3]
    data = ", ".join(repr(float(x)) for x in invert_T(T).ravel())
    (tmp_path / "cv.yaml").write_text(
        "%YAML:1.0\n---\n"
        "camera_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n"
        "  data: [400.0, 0.0, 320.0, 0.0, 401.0, 240.0, 0.0, 0.0, 1.0]\n"
        "distortion_coefficients: !!opencv-matrix\n  rows: 1\n  cols: 4\n  dt: d\n"
        "  data: [-0.1, 0.01, 0.001, -0.001]\n"
        "distortion_model: plumb_bob\nimage_width: 640\nimage_height: 480\n"
        f"T_cam_imu: !!opencv-matrix\n  rows: 4\n  cols: 4\n  dt: d\n  data: [{data}]\n"
    )
    calib = read_calibration(tmp_path / "cv.yaml")
    np.testing.assert_allclose(calib.T_I_C, T, atol=1e-12)
    assert calib.camera.model == "pinhole-radtan"
    np.testing.assert_allclose(calib.camera.intrinsics, [400, 401, 320, 240])
    assert "inverted" in calib.source


@pytest.mark.shared_data
def test_tumvi_layout_with_camchain_and_mocap(tmp_path):
    root = write_asl(
        tmp_path / "dataset-room1_512_16", size=(512, 512), gt_cols=8, calib="camchain"
    )
    seq = read_sequence(root)
    assert seq.dataset == "tumvi"
    assert "Kalibr" in seq.calib.source
    assert seq.gt.v_G_I is None and seq.gt.b_g is None
    # 90 degrees about z, written w first, read x,y,z,w.
    np.testing.assert_allclose(seq.gt.q_G_I[0], [0, 0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-12)
    np.testing.assert_allclose(seq.gt.velocity(seq.t0_ns), 0.0, atol=1e-9)  # constant pose


def test_synthetic_spec_depth_and_dataset(tmp_path):
    root = write_asl(tmp_path / "syn", size=(640, 480), depth=True)
    (root / "spec.yaml").write_text("rig: euroc\nseed: 3\nscene: room\n")
    seq = read_sequence(root)
    assert seq.synthetic and seq.spec["seed"] == 3
    assert seq.name == "syn"  # no name in the spec: the folder's
    assert seq.dataset == "euroc"  # not the EuRoC rig size: from the spec
    depth = seq.frames.load_depth(2)
    assert depth.dtype == np.float32 and float(depth[10, 10]) == pytest.approx(2.5)
    np.testing.assert_allclose(seq.gt.v_G_I[0], [0.5, 0, 0])
    np.testing.assert_allclose(seq.gt.b_a[0], [0.1, 0.2, 0.3])


def test_non_rig_camera_defaults_to_tumvi(tmp_path):
    seq = read_sequence(write_asl(tmp_path / "x", size=(640, 480)))
    assert seq.dataset == "tumvi" and not seq.synthetic


@pytest.mark.shared_data
def test_tumvi_mocap_groundtruth_speed():
    gt = read_groundtruth_csv(SHARED / "tumvi_gt" / "dataset-room1_512_16.csv")
    assert gt.v_G_I is None
    t = np.arange(gt.t_ns[0], gt.t_ns[-1], 5_000_000)
    v = gt.velocity(t)
    assert np.all(np.isfinite(v))
    speed = np.linalg.norm(v, axis=1)
    # README of the data: room1 mean speed 1.06 m/s, 95th percentile 1.89 m/s.
    assert speed.mean() == pytest.approx(1.06, abs=0.05)
    assert np.percentile(speed, 95) == pytest.approx(1.89, abs=0.1)
    # Ground-truth orientations are unit quaternions in x,y,z,w: first row w = 0.99965.
    assert gt.q_G_I[0, 3] == pytest.approx(0.9996498117, abs=1e-6)


@pytest.mark.shared_data
def test_spline_velocity_matches_euroc_file_velocity():
    """EuRoC V1_02 gives velocity in the file: the spline derivative of the positions must agree."""
    gt = read_groundtruth_csv(SHARED / "euroc_gt" / "V1_02_medium.csv")
    assert gt.v_G_I is not None
    from ffinit_core.types import GroundTruth

    pose_only = GroundTruth(gt.t_ns, gt.p_G_I, gt.q_G_I)
    t = gt.t_ns[100:-100:50]
    err = np.linalg.norm(pose_only.velocity(t) - gt.velocity(t), axis=1)
    assert np.median(err) < 0.02


@pytest.mark.shared_data
def test_tumvi_export_keeps_camchain_in_dso(tmp_path):
    root = write_asl(
        tmp_path / "dataset-room2_512_16", size=(512, 512), gt_cols=8, calib="camchain"
    )
    (root / "dso").mkdir()
    (root / "camchain-imucam.yaml").rename(root / "dso" / "camchain.yaml")
    seq = read_sequence(root)
    assert "dso/camchain.yaml" in seq.calib.source and seq.dataset == "tumvi"
    np.testing.assert_allclose(seq.calib.T_I_C, read_camchain(TUMVI_CAMCHAIN).T_I_C)


@pytest.mark.parametrize(
    "name,cols",
    [
        ("tumvi_gt/dataset-room1_512_16.csv", 8),
        ("tumvi_gt/dataset-room2_512_16.csv", 8),
        ("tumvi_gt/dataset-room3_512_16.csv", 8),
        ("euroc_gt/V1_01_easy.csv", 17),
        ("euroc_gt/V1_02_medium.csv", 17),
        ("euroc_gt/V1_03_difficult.csv", 17),
    ],
)
@pytest.mark.shared_data
def test_every_shared_groundtruth_file_reads(name, cols):
    path = SHARED / name
    gt = read_groundtruth_csv(path)
    n_rows = sum(1 for line in path.read_text().splitlines() if line and line[0] != "#")
    assert len(gt) == n_rows
    assert (gt.v_G_I is not None) == (cols == 17)
    np.testing.assert_allclose(np.linalg.norm(gt.q_G_I, axis=1), 1.0, atol=1e-12)
    t = np.linspace(gt.t_ns[0], gt.t_ns[-1], 500).astype(np.int64)
    assert np.all(np.isfinite(gt.velocity(t))) and np.all(np.isfinite(gt.position(t)))
    # Walking / flying speeds, not noise: below 5 m/s everywhere sampled.
    assert np.linalg.norm(gt.velocity(t), axis=1).max() < 5.0
