"""rosbag import: a bag written by rosbags from an ASL sequence imports back identically."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import SHARED_DATA

from ffinit_core.errors import ConfigError, DataError
from ffinit_core.io.asl import read_sequence
from ffinit_core.io.csvtable import read_csv_table
from ffinit_core.io.rosbag import export_bag, import_bag

CLIP = SHARED_DATA / "euroc_v101_static"
FRAMES = 8


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    """A ROS1 bag of the first frames of the real EuRoC clip (mono8 images, Imu, the 17-column
    ground-truth pose as TransformStamped on the TUM-VI mocap topic)."""
    return export_bag(CLIP, tmp_path_factory.mktemp("bag") / "clip.bag", max_frames=FRAMES)


def _csv(path: Path, ncols):
    return read_csv_table(path, ncols, "test", text_column=ncols == 2)


@pytest.mark.shared_data
def test_bag_imports_back_to_identical_asl_data(bag, tmp_path):
    mav0 = CLIP / "mav0"
    out = tmp_path / "imported"
    rep = import_bag(
        bag, out, calib=mav0 / "cam0" / "sensor.yaml", imu_yaml=mav0 / "imu0" / "sensor.yaml"
    )
    assert rep.images == FRAMES and rep.poses == {"mocap0": rep.poses["mocap0"]}
    # camera: same timestamps, file names and pixel bytes
    src_cam = _csv(mav0 / "cam0" / "data.csv", 2)
    got_cam = _csv(out / "mav0" / "cam0" / "data.csv", 2)
    assert np.array_equal(got_cam.t_ns, src_cam.t_ns[:FRAMES])
    for t in got_cam.t_ns:
        a = cv2.imread(str(mav0 / "cam0" / "data" / f"{t}.png"), cv2.IMREAD_UNCHANGED)
        b = cv2.imread(str(out / "mav0" / "cam0" / "data" / f"{t}.png"), cv2.IMREAD_UNCHANGED)
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes()
    # IMU: every value bit for bit, up to the last frame
    src_imu = _csv(mav0 / "imu0" / "data.csv", 7)
    got_imu = _csv(out / "mav0" / "imu0" / "data.csv", 7)
    keep = src_imu.t_ns <= src_cam.t_ns[FRAMES - 1]
    assert np.array_equal(got_imu.t_ns, src_imu.t_ns[keep])
    assert np.array_equal(got_imu.values, src_imu.values[keep])
    # pose: the 17-column file's p and q columns
    src_gt = _csv(mav0 / "state_groundtruth_estimate0" / "data.csv", 17)
    got_gt = _csv(out / "mav0" / "mocap0" / "data.csv", 8)
    gkeep = src_gt.t_ns <= src_cam.t_ns[FRAMES - 1]
    assert np.array_equal(got_gt.t_ns, src_gt.t_ns[gkeep])
    assert np.array_equal(got_gt.values, src_gt.values[gkeep, :7])
    # and the project's reader takes it: same calibration, IMU, frames as the original
    seq, ref = read_sequence(out), read_sequence(CLIP)
    assert seq.dataset == ref.dataset == "euroc"
    assert np.array_equal(seq.calib.T_I_C, ref.calib.T_I_C)
    assert seq.calib.imu_noise == ref.calib.imu_noise
    assert np.array_equal(seq.frames.load_image(3), ref.frames.load_image(3))


@pytest.mark.shared_data
def test_import_refuses_bad_inputs(bag, tmp_path):
    with pytest.raises(DataError, match="ROS bag"):
        import_bag(tmp_path / "missing.bag", tmp_path / "o1")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    with pytest.raises(ConfigError, match="new or empty folder"):
        import_bag(bag, tmp_path / "full")
    with pytest.raises(DataError, match="camera topic"):
        import_bag(bag, tmp_path / "o2", cam_topic="/cam1/image_raw")
    assert not (tmp_path / "o2").exists()  # nothing half-written under the target name
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag")
    with pytest.raises(DataError, match="readable ROS bag"):
        import_bag(junk, tmp_path / "o3")


@pytest.mark.shared_data
def test_cli_import_one_line_errors_and_success(bag, tmp_path):
    def run(*args):
        return subprocess.run(
            [sys.executable, "-m", "app.cli_import", *map(str, args)],
            capture_output=True,
            text=True,
            cwd=Path(__file__).resolve().parents[1],
        )

    bad = run(tmp_path / "nope.bag", "--out", tmp_path / "o")
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1
    ok = run(bag, "--out", tmp_path / "o", "--calib", CLIP / "mav0" / "cam0" / "sensor.yaml")
    assert ok.returncode == 0, ok.stderr
    assert f"{FRAMES} images" in ok.stdout
    shutil.rmtree(tmp_path / "o")


@pytest.mark.shared_data
def test_real_clip_bag_to_review_end_to_end(tmp_path, capsys):
    """bag -> ffinit-import -> ffinit-predict --model da3 -> ffinit-run --cache: the drone
    stands still, so every window is refused by the excitation gate before any model is
    needed (no torch, no weights), and the review says so with the measured rotation."""
    import json

    from app import cli_predict, cli_run

    mav0 = CLIP / "mav0"
    seq = tmp_path / "V1_01_clip"
    full = export_bag(CLIP, tmp_path / "full.bag", pose_topic="/vicon/firefly_sbx/firefly_sbx")
    import_bag(
        full,
        seq,
        calib=mav0 / "cam0" / "sensor.yaml",
        imu_yaml=mav0 / "imu0" / "sensor.yaml",
        groundtruth=mav0 / "state_groundtruth_estimate0" / "data.csv",
    )
    cache = tmp_path / "cache"
    argv = ["--seq", str(seq), "--model", "da3", "--out", str(cache), "--quiet"]
    capsys.readouterr()
    assert cli_predict.main(argv) == 0
    out = capsys.readouterr()
    assert "0 computed" in out.out and "refused by the window gate" in out.out
    assert "note" not in out.err  # the imported folder passes the EuRoC profile checks
    assert (seq / "mav0" / "vicon0" / "data.csv").is_file()
    code = cli_run.main(
        ["--seq", str(seq), "--t", "1.5", "--model", "da3", "--cache", str(cache), "--json"]
    )
    res = json.loads(capsys.readouterr().out)
    assert code == 1 and res["failure"]["reason"] == "obs.low_rotation"
    assert res["failure"]["measured"] < res["failure"]["threshold"] == 5.0  # EuRoC gate


def test_image_encodings_import_pixel_exact(tmp_path):
    """mono16 (TUM-VI's 16-bit bags), big-endian mono16, rgb8 and PNG-compressed images."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    T = ts.types
    rng = np.random.default_rng(0)
    g16 = rng.integers(0, 65535, (6, 5), dtype=np.uint16)
    rgb = rng.integers(0, 255, (6, 5, 3), dtype=np.uint8)
    g8 = rng.integers(0, 255, (6, 5), dtype=np.uint8)

    def header(t):
        stamp = T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
        return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id="cam0")

    def image(t, arr, enc, big=0):
        data = arr.astype(arr.dtype.newbyteorder(">")) if big else arr
        return T["sensor_msgs/msg/Image"](
            header=header(t),
            height=arr.shape[0],
            width=arr.shape[1],
            encoding=enc,
            is_bigendian=big,
            step=arr.shape[1] * arr.itemsize * (arr.shape[2] if arr.ndim == 3 else 1),
            data=np.frombuffer(data.tobytes(), np.uint8),
        )

    bag = tmp_path / "enc.bag"
    V3, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    with Writer(bag) as w:
        ci = w.add_connection("/cam0/image_raw", "sensor_msgs/msg/Image", typestore=ts)
        cc = w.add_connection("/cam0/compressed", "sensor_msgs/msg/CompressedImage", typestore=ts)
        cu = w.add_connection("/imu0", "sensor_msgs/msg/Imu", typestore=ts)
        msgs = [
            (1, image(1, g16, "mono16")),
            (2, image(2, g16, "mono16", big=1)),
            (3, image(3, rgb, "rgb8")),
        ]
        for t, m in msgs:
            w.write(ci, t, ts.serialize_ros1(m, "sensor_msgs/msg/Image"))
        png = cv2.imencode(".png", g8)[1]
        cm = T["sensor_msgs/msg/CompressedImage"](header=header(4), format="png", data=png)
        w.write(cc, 4, ts.serialize_ros1(cm, "sensor_msgs/msg/CompressedImage"))
        z = np.zeros(9)
        imu = T["sensor_msgs/msg/Imu"](
            header=header(1),
            orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),
            orientation_covariance=z,
            angular_velocity=V3(x=0.1, y=0.2, z=0.3),
            angular_velocity_covariance=z,
            linear_acceleration=V3(x=0.0, y=0.0, z=9.81),
            linear_acceleration_covariance=z,
        )
        w.write(cu, 1, ts.serialize_ros1(imu, "sensor_msgs/msg/Imu"))

    def load(out, t):
        return cv2.imread(str(out / "mav0" / "cam0" / "data" / f"{t}.png"), cv2.IMREAD_UNCHANGED)

    out = tmp_path / "raw"
    assert import_bag(bag, out).images == 3
    assert load(out, 1).dtype == np.uint16 and np.array_equal(load(out, 1), g16)
    assert np.array_equal(load(out, 2), g16)  # big-endian payload
    assert np.array_equal(load(out, 3), rgb[..., ::-1])  # stored BGR as OpenCV writes it
    out2 = tmp_path / "compressed"
    assert import_bag(bag, out2, cam_topic="/cam0/compressed").images == 1
    assert np.array_equal(load(out2, 4), g8)
    imu_csv = read_csv_table(out / "mav0" / "imu0" / "data.csv", 7, "imu")
    assert imu_csv.values.tolist() == [[0.1, 0.2, 0.3, 0.0, 0.0, 9.81]]
