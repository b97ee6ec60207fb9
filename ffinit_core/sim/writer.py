"""Writing a rendered sequence in the EuRoC ASL layout (+ depth0/) and swapping it into place.

Frames are written as they are rendered (PNG encoding on a background thread); the CSV and
sensor.yaml files follow the EuRoC formats the readers of ffinit_core.io parse.
"""

from __future__ import annotations

import os
import shutil
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np

from ffinit_core.io.world_calibration import format_world_calibration
from ffinit_core.sim.rigs import Rig

# Lossless PNG tuned for speed: zlib level 1 with run-length matching encodes a frame pair
# in ~2/3 of the time of OpenCV's default, at a similar size.
_PNG = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]


def fmt_rows(t_ns: np.ndarray, cols: np.ndarray) -> str:
    """CSV rows "t_ns,v1,v2,..." with 12 significant digits (well below sensor noise)."""
    lines = [
        f"{int(t)}," + ",".join(f"{v:.12g}" for v in row) for t, row in zip(t_ns, cols, strict=True)
    ]
    return "\n".join(lines) + "\n"


def _matrix_yaml(T: np.ndarray) -> str:
    """A 4x4 T_BS block in the EuRoC sensor.yaml layout."""
    vals = [f"{v:.17g}" for v in T.reshape(-1)]
    rows = [", ".join(vals[4 * r : 4 * r + 4]) for r in range(4)]
    return "T_BS:\n  cols: 4\n  rows: 4\n  data: [" + ",\n         ".join(rows) + "]\n"


def camera_yaml(rig: Rig, comment: str) -> str:
    """cam0/sensor.yaml of the rig (EuRoC format: T_BS = T_I_C, intrinsics, distortion)."""
    cam = rig.camera
    model = {"pinhole-radtan": "radial-tangential", "equidistant": "equidistant"}.get(
        cam.model, "none"
    )
    intr = ", ".join(f"{v:.17g}" for v in cam.intrinsics)
    dist = ", ".join(f"{v:.17g}" for v in cam.distortion)
    return (
        "%YAML:1.0\n"
        "sensor_type: camera\n"
        f"comment: {comment}\n" + _matrix_yaml(rig.T_I_C) + f"rate_hz: {rig.camera_rate_hz:g}\n"
        f"resolution: [{cam.width}, {cam.height}]\n"
        "camera_model: pinhole\n"
        f"intrinsics: [{intr}]\n"
        f"distortion_model: {model}\n"
        f"distortion_coefficients: [{dist}]\n"
    )


def world_calibration_yaml(rig: Rig) -> str:
    """cam0/world_calibration.yaml: the true calibration the world is rendered with."""
    return format_world_calibration(rig.true_T_I_C, rig.true_camera.intrinsics, rig.time_offset_s)


def imu_yaml(rig: Rig) -> str:
    """imu0/sensor.yaml of the rig (EuRoC format, continuous-time noise densities)."""
    n = rig.imu_noise
    return (
        "%YAML:1.0\n"
        "sensor_type: imu\n"
        f"comment: synthetic IMU ({rig.name} densities)\n"
        + _matrix_yaml(np.eye(4))
        + f"rate_hz: {rig.imu_rate_hz:g}\n"
        f"gyroscope_noise_density: {n.gyro_noise:g}\n"
        f"gyroscope_random_walk: {n.gyro_walk:g}\n"
        f"accelerometer_noise_density: {n.accel_noise:g}\n"
        f"accelerometer_random_walk: {n.accel_walk:g}\n"
    )


def write_frames(
    mav0: Path,
    t_cam: np.ndarray,
    render: Callable[[int], tuple[np.ndarray, np.ndarray]],
    workers: int,
    tick: Callable[[], None],
) -> None:
    """Render frame i with render(i) in this thread and encode the cam0 / depth0 PNGs on
    `workers` background threads (zlib releases the GIL, so encoding overlaps the next
    frame's ray casting; numpy's many small operations would not parallelize as well).
    workers = 0 encodes inline. The bytes do not depend on it."""
    for sub in ("cam0", "depth0"):
        (mav0 / sub / "data").mkdir(parents=True)
    names = [f"{int(t)}.png" for t in t_cam]

    def write(i: int, img: np.ndarray, mm: np.ndarray) -> None:
        cv2.imwrite(str(mav0 / "cam0" / "data" / names[i]), img, _PNG)
        cv2.imwrite(str(mav0 / "depth0" / "data" / names[i]), mm, _PNG)

    def frame(i: int) -> tuple[np.ndarray, np.ndarray]:
        img, depth = render(i)
        mm = np.rint(depth.astype(np.float64) * 1000.0)
        mm[(mm > 65535) | (mm < 0)] = 0
        return img, mm.astype(np.uint16)

    if workers <= 0:
        for i in range(len(names)):
            write(i, *frame(i))
            tick()
    else:
        pending: deque = deque()
        with ThreadPoolExecutor(workers) as pool:
            for i in range(len(names)):
                pending.append(pool.submit(write, i, *frame(i)))
                while len(pending) > 2 * workers:  # bounded memory
                    pending.popleft().result()
                tick()
            for fut in pending:
                fut.result()
    rows = [f"{int(t)},{name}" for t, name in zip(t_cam, names, strict=True)]
    table = "#timestamp [ns],filename\n" + "\n".join(rows) + "\n"
    for sub in ("cam0", "depth0"):
        (mav0 / sub / "data.csv").write_text(table)


def swap_into_place(tmp: Path, out_dir: Path) -> None:
    """Rename the finished folder onto out_dir; an earlier output is moved aside first."""
    old = None
    if out_dir.exists():
        old = out_dir.parent / f".{out_dir.name}.old.{os.getpid()}"
        os.replace(out_dir, old)
    os.replace(tmp, out_dir)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
