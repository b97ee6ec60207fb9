"""The messages a user with real data meets (issue 30, item 7): IMU values no IMU can report
refused by the reader with file, line and range (as NaN is); a calibration whose resolution
is not the images' refused naming both sizes and files; a real sequence without predictions
told how to get them. Truth: the sourced bounds of ffinit_core/io/imu_limits.py and the
files written here."""

from __future__ import annotations

import math
import re

import pytest
from test_io_helpers import write_asl

from ffinit_core.errors import DataError
from ffinit_core.io.asl import read_sequence
from ffinit_core.io.imu_limits import ACCEL_LIMIT, GYRO_LIMIT


def _imu_row(seq_dir, lineno: int, gyro: tuple, accel: tuple) -> tuple:
    imu = seq_dir / "mav0" / "imu0" / "data.csv"
    lines = imu.read_text().splitlines()
    t = lines[lineno - 1].split(",")[0]
    lines[lineno - 1] = ",".join([t, *map(str, gyro), *map(str, accel)])
    imu.write_text("\n".join(lines) + "\n")
    return imu


def test_the_bounds_are_twice_the_widest_full_scales():
    assert GYRO_LIMIT == pytest.approx(2 * math.radians(4000.0))  # LSM6DSV32X: ±4000 dps
    assert ACCEL_LIMIT == pytest.approx(2 * 200 * 9.80665)  # ADXL375: ±200 g


@pytest.mark.parametrize(
    "gyro, accel, word, axis",
    [((0.0, 300.0, 0.0), (0.0, 0.0, 9.81), "gyroscope", "y"),
     ((0.0, 0.0, 0.0), (0.0, 0.0, -1e5), "accelerometer", "z")],
)  # fmt: skip
def test_an_impossible_imu_value_names_file_line_and_range(tmp_path, gyro, accel, word, axis):
    seq_dir = write_asl(tmp_path / "seq")
    imu = _imu_row(seq_dir, 12, gyro, accel)
    with pytest.raises(DataError) as info:
        read_sequence(seq_dir)
    err = info.value
    assert err.path == imu and err.line == 12
    text = str(err)
    assert f"a {word} reading within ±" in text and f"on {axis}" in text, text
    assert re.search(r"found -?\d", text)


def test_a_fast_but_possible_imu_value_is_read(tmp_path):
    """4000 °/s and 200 g (the widest full scales) are values a real IMU can report."""
    seq_dir = write_asl(tmp_path / "seq")
    _imu_row(seq_dir, 12, (math.radians(4000.0), 0.0, 0.0), (0.0, 200 * 9.80665, 0.0))
    seq = read_sequence(seq_dir)
    assert seq.imu.gyro.max() == pytest.approx(math.radians(4000.0))


def test_a_calibration_of_other_images_names_both_sizes(tmp_path):
    seq_dir = write_asl(tmp_path / "seq", size=(512, 512))
    yaml = seq_dir / "mav0" / "cam0" / "sensor.yaml"
    yaml.write_text(yaml.read_text().replace("[512, 512]", "[640, 480]"))
    with pytest.raises(DataError) as info:
        read_sequence(seq_dir)
    text = str(info.value)
    assert info.value.path == yaml
    assert "512x512 px" in text and "found 640x480" in text and ".png" in text, text


def test_a_real_sequence_without_predictions_says_how_to_get_them(tmp_path):
    from ffinit_core.models.emulator import Emulator

    seq = read_sequence(write_asl(tmp_path / "seq", gt_cols=17))
    with pytest.raises(DataError) as info:
        Emulator(seq)
    text = str(info.value)
    assert "ffinit-predict" in text and "--cache" in text and "GPU" in text, text
