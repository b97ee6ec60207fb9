"""The two simulated sensor rigs: cam0 + IMU of TUM-VI (512) and of EuRoC.

Numbers are the datasets' own calibrations, stored here so that simulation never needs
../shared at run time: TUM-VI cam0 from the Kalibr camchain (T_cam_imu, inverted to T_I_C),
EuRoC cam0 from its sensor.yaml (T_BS is already T_I_C: the EuRoC body frame is the IMU).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ffinit_core.camera import CameraModel
from ffinit_core.errors import ConfigError
from ffinit_core.types import EUROC_IMU_NOISE, TUMVI_IMU_NOISE, ImuNoise

_TUMVI_T_CAM_IMU = np.array(
    [
        [-0.9995250378696743, 0.029615343885863205, -0.008522328211654736, 0.04727988224914392],
        [0.0075019185074052044, -0.03439736061393144, -0.9993800792498829, -0.047443232143367084],
        [-0.02989013031643309, -0.998969345370175, 0.03415885127385616, -0.0681999605066297],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
_EUROC_T_BS = np.array(
    [
        [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975],
        [0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768],
        [-0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949],
        [0.0, 0.0, 0.0, 1.0],
    ]
)


@dataclass(frozen=True, eq=False)
class Rig:
    """cam0 model, T_I_C [4,4] (camera -> IMU), IMU noise densities, rates, source note."""

    name: str
    camera: CameraModel
    T_I_C: np.ndarray
    imu_noise: ImuNoise
    camera_rate_hz: float
    imu_rate_hz: float
    source: str


def _tumvi() -> Rig:
    cam = CameraModel(
        "equidistant",
        512,
        512,
        np.array([190.97847715128717, 190.9733070521226, 254.93170605935475, 256.8974428996504]),
        np.array(
            [
                0.0034823894022493434,
                0.0007150348452162257,
                -0.0020532361418706202,
                0.00020293673591811182,
            ]
        ),
    )
    return Rig(
        "tumvi",
        cam,
        np.linalg.inv(_TUMVI_T_CAM_IMU),
        TUMVI_IMU_NOISE,
        20.0,
        200.0,
        "TUM-VI 512 cam0, Kalibr camchain-imucam (T_cam_imu inverted)",
    )


def _euroc() -> Rig:
    cam = CameraModel(
        "pinhole-radtan",
        752,
        480,
        np.array([458.654, 457.296, 367.215, 248.375]),
        np.array([-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]),
    )
    return Rig(
        "euroc",
        cam,
        _EUROC_T_BS.copy(),
        EUROC_IMU_NOISE,
        20.0,
        200.0,
        "EuRoC cam0 sensor.yaml T_BS",
    )


RIGS = ("tumvi", "euroc")


def get_rig(name: str) -> Rig:
    """The rig called name (tumvi | euroc)."""
    if name == "tumvi":
        return _tumvi()
    if name == "euroc":
        return _euroc()
    raise ConfigError("rig", name, f"one of {list(RIGS)}")
