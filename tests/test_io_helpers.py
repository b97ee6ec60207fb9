"""Builders of small ASL folders for the io tests (no tests here)."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
from conftest import SHARED_DATA

SHARED = SHARED_DATA
EUROC_CLIP = SHARED / "euroc_v101_static"
TUMVI_CAMCHAIN = SHARED / "calib" / "tumvi_512_camchain-imucam.yaml"

EUROC_SENSOR = """%YAML:1.0
sensor_type: camera
T_BS:
  cols: 4
  rows: 4
  data: [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975,
         0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768,
        -0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949,
         0.0, 0.0, 0.0, 1.0]
rate_hz: 20
resolution: [{w}, {h}]
camera_model: {cam_model}
intrinsics: [458.654, 457.296, 367.215, 248.375]
distortion_model: {dist_model}
distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
"""


def write_asl(
    root: Path,
    n_frames: int = 4,
    size: tuple[int, int] = (752, 480),
    cam_model: str = "pinhole",
    dist_model: str = "radial-tangential",
    gt_cols: int = 17,
    depth: bool = False,
    calib: str = "sensor",
) -> Path:
    """A tiny ASL sequence in root (frames at 20 Hz, IMU at 200 Hz, gt at 200 Hz).

    calib: "sensor" (EuRoC cam0/sensor.yaml), "camchain" (the TUM-VI camchain beside mav0).
    """
    mav0 = root / "mav0"
    t0 = 1_000_000_000_000
    t_cam = t0 + np.arange(n_frames) * 50_000_000
    (mav0 / "cam0" / "data").mkdir(parents=True, exist_ok=True)
    w, h = size
    lines = ["#timestamp [ns],filename"]
    for t in t_cam:
        cv2.imwrite(str(mav0 / "cam0" / "data" / f"{t}.png"), np.full((h, w), 128, np.uint8))
        lines.append(f"{t},{t}.png")
    (mav0 / "cam0" / "data.csv").write_text("\n".join(lines) + "\n")
    if depth:
        (mav0 / "depth0" / "data").mkdir(parents=True, exist_ok=True)
        for t in t_cam:
            cv2.imwrite(
                str(mav0 / "depth0" / "data" / f"{t}.png"), np.full((h, w), 2500, np.uint16)
            )
        (mav0 / "depth0" / "data.csv").write_text("\n".join(lines) + "\n")
    if calib == "sensor":
        (mav0 / "cam0" / "sensor.yaml").write_text(
            EUROC_SENSOR.format(w=w, h=h, cam_model=cam_model, dist_model=dist_model)
        )
    else:
        shutil.copy(TUMVI_CAMCHAIN, root / "camchain-imucam.yaml")
    n_imu = (n_frames - 1) * 10 + 1
    t_imu = t0 + np.arange(n_imu) * 5_000_000
    (mav0 / "imu0").mkdir(parents=True, exist_ok=True)
    rows = ["#timestamp [ns],wx,wy,wz,ax,ay,az"]
    rows += [f"{t},0.01,0.02,0.03,0.0,0.0,9.81" for t in t_imu]
    (mav0 / "imu0" / "data.csv").write_text("\n".join(rows) + "\n")
    # p = [1, 2, 3], q (w, x, y, z) = 90 degrees about z; 17 columns add v, b_g, b_a.
    row = "1.0,2.0,3.0,0.7071067811865476,0.0,0.0,0.7071067811865476"
    if gt_cols == 17:
        gdir = mav0 / "state_groundtruth_estimate0"
        row += ",0.5,0,0,0.01,0.02,0.03,0.1,0.2,0.3"
    else:
        gdir = mav0 / "mocap0"
    gdir.mkdir(parents=True, exist_ok=True)
    grows = ["#t,..."] + [f"{t},{row}" for t in t_imu]
    (gdir / "data.csv").write_text("\n".join(grows) + "\n")
    return root
