"""Bad input raises DataError naming the file, the 1-based line and what was expected."""

from __future__ import annotations

import re

import pytest
from test_io_helpers import write_asl

from ffinit_core.errors import DataError
from ffinit_core.io.asl import read_sequence
from ffinit_core.io.groundtruth import read_groundtruth_csv


@pytest.fixture
def seq_dir(tmp_path):
    return write_asl(tmp_path / "seq")


def _edit_line(path, lineno, new):
    lines = path.read_text().splitlines()
    lines[lineno - 1] = new
    path.write_text("\n".join(lines) + "\n")


def _raises(root, path, line, expected_regex):
    with pytest.raises(DataError) as info:
        read_sequence(root)
    err = info.value
    assert err.path == path
    assert err.line == line
    assert re.search(expected_regex, str(err)), str(err)
    assert str(path) in str(err) and (line is None or f"line {line}" in str(err))


def test_missing_imu_file(seq_dir):
    imu = seq_dir / "mav0" / "imu0" / "data.csv"
    imu.unlink()
    _raises(seq_dir, imu, None, "existing file .*IMU")


def test_missing_image(seq_dir):
    csv = seq_dir / "mav0" / "cam0" / "data.csv"
    first = csv.read_text().splitlines()[1].split(",")[1]
    (seq_dir / "mav0" / "cam0" / "data" / first).unlink()
    _raises(seq_dir, csv, 2, "existing file .*png")


def test_not_an_asl_folder(tmp_path):
    with pytest.raises(DataError, match="mav0"):
        read_sequence(tmp_path)


def test_unsorted_timestamps(seq_dir):
    imu = seq_dir / "mav0" / "imu0" / "data.csv"
    lines = imu.read_text().splitlines()
    lines[5], lines[6] = lines[6], lines[5]
    imu.write_text("\n".join(lines) + "\n")
    _raises(seq_dir, imu, 7, "strictly increasing .*decreasing")


def test_duplicated_timestamps(seq_dir):
    csv = seq_dir / "mav0" / "cam0" / "data.csv"
    lines = csv.read_text().splitlines()
    lines.insert(3, lines[2])
    csv.write_text("\n".join(lines) + "\n")
    _raises(seq_dir, csv, 4, "strictly increasing .*duplicated")


def test_nan_row(seq_dir):
    imu = seq_dir / "mav0" / "imu0" / "data.csv"
    t = imu.read_text().splitlines()[9].split(",")[0]
    _edit_line(imu, 10, f"{t},0.01,nan,0.03,0,0,9.81")
    _raises(seq_dir, imu, 10, "finite numbers")


def test_truncated_csv(seq_dir):
    """A file cut off in the middle of its last row (as an interrupted copy leaves it)."""
    imu = seq_dir / "mav0" / "imu0" / "data.csv"
    text = imu.read_text()
    imu.write_text(text[: len(text) - 12])
    n = len(imu.read_text().splitlines())
    _raises(seq_dir, imu, n, "7 comma-separated columns")


def test_wrong_column_count(seq_dir):
    gt = seq_dir / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    _edit_line(gt, 3, "1000000005000000,1,2,3,1,0,0,0,0,0,0")
    _raises(seq_dir, gt, 3, "17 comma-separated columns")


def test_groundtruth_column_count_not_8_or_17(tmp_path):
    path = tmp_path / "gt.csv"
    path.write_text("#t,...\n1,0,0,0,1,0,0\n")
    with pytest.raises(DataError) as info:
        read_groundtruth_csv(path)
    assert info.value.line == 2 and "8 or 17" in str(info.value)


def test_non_unit_quaternion(tmp_path):
    path = tmp_path / "gt.csv"
    path.write_text("#t\n1,0,0,0,1,0,0,0\n2,0,0,0,2,0,0,0\n")
    with pytest.raises(DataError) as info:
        read_groundtruth_csv(path)
    assert info.value.line == 3 and "unit quaternion" in str(info.value)


def test_bad_timestamp_text(seq_dir):
    imu = seq_dir / "mav0" / "imu0" / "data.csv"
    _edit_line(imu, 4, "12.5e3,0,0,0,0,0,9.81")
    _raises(seq_dir, imu, 4, "integer timestamp")


def test_unknown_distortion_model(tmp_path):
    root = write_asl(tmp_path / "s", dist_model="omni-radtan")
    _raises(root, root / "mav0" / "cam0" / "sensor.yaml", 14, "distortion_model one of")


def test_unknown_camera_model(tmp_path):
    root = write_asl(tmp_path / "s", cam_model="omni")
    _raises(root, root / "mav0" / "cam0" / "sensor.yaml", 12, "camera_model 'pinhole'")


def test_wrong_distortion_coefficient_count(tmp_path):
    root = write_asl(tmp_path / "s", dist_model="equidistant")
    yaml_path = root / "mav0" / "cam0" / "sensor.yaml"
    text = yaml_path.read_text().replace(", 1.76187114e-05]", "]")
    yaml_path.write_text(text)
    _raises(root, yaml_path, 15, "4 finite coefficients")


def test_broken_yaml_names_its_line(tmp_path):
    root = write_asl(tmp_path / "s")
    yaml_path = root / "mav0" / "cam0" / "sensor.yaml"
    lines = yaml_path.read_text().splitlines()
    lines[12] = "resolution: [752, 480"  # line 13: unclosed bracket
    yaml_path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError) as info:
        read_sequence(root)
    assert info.value.path == yaml_path and "valid YAML" in str(info.value)
    assert info.value.line is not None and 13 <= info.value.line <= 15


def test_missing_calibration(tmp_path):
    root = write_asl(tmp_path / "s")
    (root / "mav0" / "cam0" / "sensor.yaml").unlink()
    with pytest.raises(DataError, match="camchain-imucam.yaml"):
        read_sequence(root)


def test_depth_timestamps_must_match_cam0(tmp_path):
    root = write_asl(tmp_path / "s", depth=True)
    csv = root / "mav0" / "depth0" / "data.csv"
    lines = csv.read_text().splitlines()
    csv.write_text("\n".join(lines[:-1]) + "\n")
    _raises(root, csv, None, "same timestamps as cam0")


def test_header_without_hash_and_bom_are_accepted(tmp_path):
    path = tmp_path / "gt.csv"
    path.write_text("\ufefftimestamp,px,py,pz,qw,qx,qy,qz\n5,1,2,3,1,0,0,0\n6,1,2,3,1,0,0,0\n")
    gt = read_groundtruth_csv(path)
    assert list(gt.t_ns) == [5, 6]
    # ... but a word in a later row is still an error on its line.
    path.write_text("t,px,py,pz,qw,qx,qy,qz\n5,1,2,3,1,0,0,0\nsix,1,2,3,1,0,0,0\n")
    with pytest.raises(DataError) as info:
        read_groundtruth_csv(path)
    assert info.value.line == 3 and "integer timestamp" in str(info.value)
