"""The simulated sensor rigs: cam0 + IMU of TUM-VI (512), of EuRoC, and a RealSense D455.

Numbers are the datasets' own calibrations, stored here so that simulation never needs
../shared at run time: TUM-VI cam0 from the Kalibr camchain (T_cam_imu, inverted to T_I_C),
EuRoC cam0 from its sensor.yaml (T_BS is already T_I_C: the EuRoC body frame is the IMU).
The D455 rig is D455-*like* (the paper's self-collected data: 30 Hz RGB, 200 Hz consumer
IMU): its numbers are the sensor's data-sheet class, not a calibration (docs/simulation.md).

Every rig also carries the defaults of its image formation (``Imaging``: exposure control,
sensor noise, vignetting); docs/simulation.md gives the source of each number.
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


@dataclass(frozen=True)
class Imaging:
    """Image-formation defaults of a rig (the ``image`` section of a spec, sim/spec.py).

    exposure: "auto" (follows the scene's brightness) or "fixed"; ref_exposure_ms: the
    exposure at which the renderer's grey levels are what the sensor reads (unit gain, no
    vignetting, light 1), i.e. the rig's typical indoor exposure; min/max_exposure_ms: the
    auto-exposure's range, max_gain its gain range [1, max_gain] used once the exposure is
    at its maximum; ae_target: the mean grey level auto-exposure aims at.
    electrons_per_dn: photo-electrons per grey level at unit gain (shot noise: variance
    gain / electrons_per_dn per grey level); read_noise_dn: read noise std at unit gain
    [grey levels]; vignetting: exponent k of the falloff cos(field angle)^k.
    """

    exposure: str
    ref_exposure_ms: float
    min_exposure_ms: float
    max_exposure_ms: float
    max_gain: float
    ae_target: float
    electrons_per_dn: float
    read_noise_dn: float
    vignetting: float


@dataclass(frozen=True, eq=False)
class Rig:
    """cam0 model, T_I_C [4,4] (camera -> IMU), IMU noise densities, rates, source note,
    and the defaults of its image formation."""

    name: str
    camera: CameraModel
    T_I_C: np.ndarray
    imu_noise: ImuNoise
    camera_rate_hz: float
    imu_rate_hz: float
    source: str
    imaging: Imaging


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
        # Auto exposure of a few ms indoors (TUM-VI paper); the 512 images are the 1024
        # sensor binned 2x2, so 4x the electrons per grey level of one sensor pixel.
        Imaging("auto", 4.0, 0.02, 20.0, 4.0, 110.0, 160.0, 0.35, 1.0),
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
        # MT9V034 global shutter under the VI-Sensor's auto exposure (max 500 rows ~ 16 ms)
        # and auto gain (analog gain 16..64 = 1x..4x).
        Imaging("auto", 10.0, 0.05, 16.0, 4.0, 110.0, 80.0, 0.35, 1.5),
    )


#: D455 IMU (Bosch BMI055) noise densities from its data sheet: gyro 0.014 deg/s/sqrt(Hz),
#: accel 150 ug/sqrt(Hz); bias walks (not in the data sheet) as VINS-Fusion's RealSense
#: config suggests for this IMU (gyr_w 4e-5, acc_w 2e-3).
D455_IMU_NOISE = ImuNoise(2.44e-4, 4.0e-5, 1.47e-3, 2.0e-3, 200.0)
#: D455-like colour camera T_I_C: optical axis along the IMU's x (camera x = -y_I, y = -z_I),
#: 3 cm beside the IMU (a RealSense's IMU sits near the depth module, not the RGB sensor).
_D455_T_I_C = np.array(
    [
        [0.0, 0.0, 1.0, 0.005],
        [-1.0, 0.0, 0.0, -0.03],
        [0.0, -1.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
)


def _d455() -> Rig:
    # 640x480 of the OV9782 global-shutter RGB sensor (90 x 65 deg at its full 1280x800);
    # an undistorted pinhole of ~80 deg horizontal field of view at 640x480.
    cam = CameraModel("pinhole", 640, 480, np.array([385.0, 385.0, 320.0, 240.0]))
    return Rig(
        "d455",
        cam,
        _D455_T_I_C.copy(),
        D455_IMU_NOISE,
        30.0,
        200.0,
        "D455-like RGB cam (640x480 pinhole) + BMI055-class IMU, data-sheet values",
        # Consumer RGB auto exposure indoors runs long (up to the 33 ms frame time);
        # small pixels: few electrons per grey level.
        Imaging("auto", 8.0, 0.02, 30.0, 8.0, 110.0, 28.0, 0.4, 1.5),
    )


RIGS = ("tumvi", "euroc", "d455")


def get_rig(name: str) -> Rig:
    """The rig called name (tumvi | euroc | d455)."""
    if name == "tumvi":
        return _tumvi()
    if name == "euroc":
        return _euroc()
    if name == "d455":
        return _d455()
    raise ConfigError("rig", name, f"one of {list(RIGS)}")
