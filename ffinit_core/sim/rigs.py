"""The simulated sensor rigs: cam0 + IMU of TUM-VI (512), of EuRoC, and a RealSense D455.

Every number is the calibration registry's (ffinit_core/world: ``rig.*`` the nominal
geometry and rates, ``imu.*`` the noise densities, ``calib.*`` the calibration error): the
datasets' own calibrations (TUM-VI cam0 from the Kalibr camchain, T_cam_imu inverted to
T_I_C; EuRoC cam0 from its sensor.yaml, whose T_BS is T_I_C), and for the D455-like rig of
the paper's self-collected data, sourced figures of that device (docs/simulation.md).

A rig has two calibrations: the *nominal* one (``camera``, ``T_I_C``), which the sequence's
sensor.yaml files give the estimator, and the *true* one (``true_camera``, ``true_T_I_C``,
``time_offset_s``) the world is rendered with when the spec turns the calibration error on
(``calib_error: true``): the residual error of a real calibration (registry ``calib.*``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from ffinit_core.camera import CameraModel
from ffinit_core.errors import ConfigError
from ffinit_core.types import ImuNoise
from ffinit_core.world import REGISTRY

RIGS = ("tumvi", "euroc", "d455")
_SOURCE = {
    "tumvi": "TUM-VI 512 cam0, Kalibr camchain-imucam (T_cam_imu inverted)",
    "euroc": "EuRoC cam0 sensor.yaml T_BS",
    "d455": "D455-like RGB cam (640x480 pinhole) + BMI055 IMU (OpenVINS rs_d455, "
    "librealsense), docs/simulation.md",
}


@dataclass(frozen=True, eq=False)
class Rig:
    """cam0 model and T_I_C [4,4] (camera -> IMU) as the estimator gets them (nominal), IMU
    noise densities, rates, a source note, and the true calibration the world renders with
    under calibration error (equal to the nominal one without it)."""

    name: str
    camera: CameraModel
    T_I_C: np.ndarray
    imu_noise: ImuNoise
    camera_rate_hz: float
    imu_rate_hz: float
    source: str
    true_camera: CameraModel
    true_T_I_C: np.ndarray
    time_offset_s: float = 0.0

    @property
    def calib_error(self) -> bool:
        """True when the world's calibration differs from the nominal one."""
        return bool(
            self.time_offset_s != 0.0
            or not np.array_equal(self.true_T_I_C, self.T_I_C)
            or not np.array_equal(self.true_camera.intrinsics, self.camera.intrinsics)
        )


def rig_values(name: str, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The registry's rig, imu and calib values of rig name, with overrides {name: value}."""
    if name not in RIGS:
        raise ConfigError("rig", name, f"one of {list(RIGS)}")
    ctx = {"rig": name}
    vals = REGISTRY.values(("rig", "imu", "calib"), ctx)
    for key, val in (overrides or {}).items():
        if key in vals:
            vals[key] = REGISTRY.check_override(key, val, ctx)
    return vals


def get_rig(name: str, overrides: Mapping[str, Any] | None = None,
            calib_error: bool = False) -> Rig:  # fmt: skip
    """The rig called name (tumvi | euroc | d455) from the registry, with overrides of its
    rig / imu / calib parameters; calib_error: render with the true calibration."""
    v = rig_values(name, overrides)
    w, h = v["rig.resolution"]
    intr = np.array(v["rig.intrinsics"], float)
    dist = np.array(v["rig.distortion"], float)
    camera = CameraModel(v["rig.camera_model"], int(w), int(h), intr, dist)
    T_I_C = np.array(v["rig.T_I_C"], float)
    noise = ImuNoise(v["imu.gyro_noise"], v["imu.gyro_walk"], v["imu.accel_noise"],
                     v["imu.accel_walk"], v["rig.imu_rate_hz"])  # fmt: skip
    true_camera, true_T, offset = camera, T_I_C, 0.0
    if calib_error:
        f = np.array(v["calib.focal_error_rel"], float)
        pp = np.array(v["calib.principal_point_error_px"], float)
        true_intr = np.concatenate([intr[:2] * (1.0 + f), intr[2:] + pp])
        true_camera = CameraModel(camera.model, camera.width, camera.height, true_intr, dist)
        dR = Rotation.from_rotvec(np.radians(v["calib.rotation_error_deg"])).as_matrix()
        true_T = T_I_C.copy()
        true_T[:3, :3] = T_I_C[:3, :3] @ dR
        true_T[:3, 3] = T_I_C[:3, 3] + np.array(v["calib.translation_error_m"], float)
        offset = float(v["calib.time_offset_ms"]) * 1e-3
    return Rig(
        name, camera, T_I_C, noise, float(v["rig.camera_rate_hz"]), float(v["rig.imu_rate_hz"]),
        _SOURCE[name], true_camera, true_T, offset,
    )  # fmt: skip
