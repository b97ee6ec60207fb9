"""Values no real IMU can report: the readers refuse them, naming the file, the line and the
range, as they refuse NaN (a sample beyond them would reach the solvers and end as an
``error.*`` failure of every attempt on that window).

The bounds are twice the widest full-scale ranges of MEMS inertial sensors (a sensor
saturates at its full scale, so it never reports more):
- gyroscope: ±4000 °/s, ST LSM6DSV32X (datasheet DM00741847, "±125/±250/±500/±1000/±2000/
  ±4000 dps full scale"; the same on LSM6DSV / LSM6DSV16X) -> ``GYRO_LIMIT`` = 8000 °/s;
- accelerometer: ±200 g, Analog Devices ADXL375 (a high-g accelerometer; consumer IMUs stop
  at ±16 / ±32 g) -> ``ACCEL_LIMIT`` = 400 g.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ffinit_core.errors import DataError

STANDARD_GRAVITY = 9.80665
#: |angular rate| per axis above this (rad/s; 8000 °/s) is refused.
GYRO_LIMIT = math.radians(8000.0)
#: |specific force| per axis above this (m/s^2; 400 g) is refused.
ACCEL_LIMIT = 400.0 * STANDARD_GRAVITY
_AXES = ("x", "y", "z")


def check_imu_range(path: Path, gyro: np.ndarray, accel: np.ndarray, lines: np.ndarray) -> None:
    """DataError at the first sample (its 1-based ``lines`` entry) with an axis beyond
    GYRO_LIMIT or ACCEL_LIMIT: file, line, the range and the value found."""
    for name, values, limit, unit, source in (
        ("gyroscope", gyro, GYRO_LIMIT, "rad/s", "8000 °/s: twice the widest gyro full scale"),
        ("accelerometer", accel, ACCEL_LIMIT, "m/s^2", "400 g: twice the widest accel full scale"),
    ):
        bad = np.abs(np.asarray(values, float)) > limit
        if not bad.any():
            continue
        row, axis = (int(k) for k in np.argwhere(bad)[0])
        raise DataError(
            path,
            int(lines[row]),
            f"a {name} reading within ±{limit:.4g} {unit} per axis ({source}; "
            "ffinit_core/io/imu_limits.py)",
            f"{values[row, axis]:.6g} {unit} on {_AXES[axis]}",
        )
