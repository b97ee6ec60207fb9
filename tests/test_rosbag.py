"""rosbag import: a bag written by rosbags from an ASL sequence imports back identically."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from ffinit_core.errors import ConfigError, DataError
from ffinit_core.io.asl import read_sequence
from ffinit_core.io.csvtable import read_csv_table
from ffinit_core.io.rosbag import export_bag, import_bag

CLIP = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "euroc_v101_static"
FRAMES = 8


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    """A ROS1 bag of the first frames of the real EuRoC clip (mono8 images, Imu, the 17-column
    ground-truth pose as TransformStamped on the TUM-VI mocap topic)."""
    return export_bag(CLIP, tmp_path_factory.mktemp("bag") / "clip.bag", max_frames=FRAMES)


def _csv(path: Path, ncols):
    return read_csv_table(path, ncols, "test", text_column=ncols == 2)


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
