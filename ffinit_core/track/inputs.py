"""A sequence as the tracker reads it: camera frames on the model grid, the IMU, calibration.

The tracker runs on the model grid (the ideal pinhole the initializer uses, e.g. TUM-VI
518x392, K = [309.8, 309.8, 259, 196]): projection there is exact pinhole, so gtsam's
``Cal3_S2`` needs no distortion model; ``PinholeGrid.remap`` resamples each raw frame.
Decoding goes through ``CameraFrames.load_images`` (parallel threads, its LRU cache).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ffinit_core.camera import model_grid_for
from ffinit_core.track.records import SensorData
from ffinit_core.types import ImuData


def sensor_data(sequence: Any, imu: ImuData | None = None, gravity: float = 9.81) -> SensorData:
    """SensorData of a Sequence (imu: other IMU samples to use, e.g. noise-free ones)."""
    grid = model_grid_for(sequence)
    raw = sequence.calib.camera
    frames = sequence.frames

    def images(indices: list[int]) -> list[np.ndarray]:
        return [grid.remap(img, raw) for img in frames.load_images(indices)]

    return SensorData(
        frame_t_ns=np.asarray(frames.t_ns, np.int64),
        images=images,
        camera=grid,
        T_I_C=np.asarray(sequence.calib.T_I_C, float),
        imu=imu if imu is not None else sequence.imu,
        noise=sequence.calib.imu_noise,
        gravity=float(gravity),
    )
