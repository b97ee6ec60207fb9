"""The regime map's sweeps: which world parameter, at which levels, and which real rig shows
each level (the one table of them; the defaults themselves are the registry's).

A level is a number on the parameter's own axis (a vector parameter's: its norm, along the
default's direction: ``Registry.level_value``); the registry checks it against the
parameter's plausible range. ``model`` is not a world parameter: its level multiplies the
emulator profile's error magnitudes (``models.profiles.scaled``, ``vggt@1.5``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ffinit_core.world import REGISTRY

OV = "OpenVINS config/{}/kalibr_imu_chain.yaml (rpng/open_vins @ 6948812)"
REG = "the registry's {} entry"


@dataclass(frozen=True)
class Level:
    value: float
    shows: str  # which real rig (or source) shows this level; "assumed: ..." when none


@dataclass(frozen=True)
class Sweep:
    """One parameter swept alone. name: the registry parameter (``model``: the emulator's
    error scale); fixed_exposure: the level is a fixed exposure time (ms) and the scene's
    light is set to ref_exposure / level, so the grey levels (and the photon noise) stay
    as at the reference exposure and only the motion blur changes."""

    key: str
    title: str
    name: str
    unit: str
    levels: tuple[Level, ...]
    log: bool = False  # levels spaced on a log axis (figures, crossover interpolation)
    fixed_exposure: bool = False

    def values(self) -> tuple[float, ...]:
        return tuple(lv.value for lv in self.levels)


SWEEPS: tuple[Sweep, ...] = (
    Sweep("noise", "image noise (photo-electrons per grey level; fewer: noisier)",
          "image.electrons_per_dn", "e-/DN", (
              Level(10.0, "assumed: the registry range's noisy end"),
              Level(28.0, REG.format("d455") + " (small consumer RGB pixel, assumed)"),
              Level(80.0, REG.format("euroc") + ": fitted to the real V1_01 clip's 1.05 DN "
                    "temporal noise (image_statistics.py)"),
              Level(160.0, REG.format("tumvi") + " (2x2-binned 512 images, assumed)"),
          ), log=True),
    Sweep("exposure", "motion blur: fixed exposure time at constant brightness",
          "image.exposure_ms", "ms", (
              Level(1.0, "assumed: a bright scene's auto exposure"),
              Level(4.0, REG.format("tumvi") + " (TUM-VI's auto exposure of a few ms, "
                    "assumed)"),
              Level(10.0, REG.format("euroc") + " (assumed)"),
              Level(16.0, "the VI-Sensor's 16 ms exposure ceiling (EuRoC, sourced)"),
          ), log=True, fixed_exposure=True),
    Sweep("texture", "texture supply (room texture contrast)", "texture.contrast", "DN", (
              Level(5.0, "assumed: the registry range's low end (a bare wall)"),
              Level(15.0, "assumed: between"),
              Level(45.0, REG.format("room") + ": fitted to the real V1_01 clip's corner and "
                    "gradient statistics"),
              Level(80.0, "assumed: the registry range's high end"),
          ), log=True),
    Sweep("gyro_bias", "gyro bias magnitude", "imu.gyro_bias", "rad/s", (
              Level(7.6e-5, REG.format("tumvi") + ": BMI160 residual after basalt's "
                    "calibration"),
              Level(1.8e-3, REG.format("d455") + ": BMI055 librealsense calibration "
                    "(#6030)"),
              Level(0.02, "assumed: between"),
              Level(0.08, REG.format("euroc") + ": ADIS16448 ground-truth bias of V1_01"),
          ), log=True),
    Sweep("accel_bias", "accelerometer bias magnitude", "imu.accel_bias", "m/s²", (
              Level(7.8e-3, REG.format("tumvi") + ": BMI160 residual after basalt's "
                    "calibration"),
              Level(0.075, REG.format("euroc") + ": ADIS16448 ground-truth bias of V1_01"),
              Level(0.148, REG.format("d455") + ": BMI055 librealsense calibration "
                    "(#6030)"),
              Level(0.3, "assumed: the registry range's high end (an uncalibrated unit)"),
          ), log=True),
    Sweep("gyro_noise", "gyro noise density", "imu.gyro_noise", "rad/s/√Hz", (
              Level(1.03e-4, "D455 BMI055 Allan values, " + OV.format("rs_d455")),
              Level(1.6968e-4, "EuRoC ADIS16448 Kalibr values, " + OV.format("euroc_mav")),
              Level(5.4167e-4, "T265 BMI055 Allan values x5 as VIO runs them (inflated), "
                    + OV.format("rs_t265")),
              Level(1.0e-3, "KAIST VIO as VIO runs it (inflated), " + OV.format("kaist_vio")),
          ), log=True),
    Sweep("accel_noise", "accelerometer noise density", "imu.accel_noise", "m/s²/√Hz", (
              Level(1.04e-3, "D455 BMI055 Allan values, " + OV.format("rs_d455")),
              Level(2.0e-3, "EuRoC ADIS16448 Kalibr values, " + OV.format("euroc_mav")),
              Level(2.8e-3, REG.format("tumvi") + ": BMI160 Kalibr values"),
              Level(7.32e-3, "T265 BMI055 Allan values x5 as VIO runs them (inflated), "
                    + OV.format("rs_t265")),
          ), log=True),
    Sweep("model", "model quality (emulator error scale; 1: the vggt profile)", "model", "×", (
              Level(0.5, "the pi3 profile's pose errors are ~0.5x vggt's (registry)"),
              Level(1.0, "the vggt profile (fitted to the paper's TUM-VI linear stage)"),
              Level(1.5, "assumed: a weaker model"),
              Level(2.0, "assumed: a weaker model"),
          )),
    Sweep("calib_rot", "camera-IMU rotation error (norm)", "calib.rotation_error_deg", "°", (
              Level(0.0, "a perfect calibration"),
              Level(0.034, REG.format("tumvi") + ": basalt vs Kalibr calibration"),
              Level(0.34, REG.format("euroc") + ": basalt vs EuRoC's calibration"),
              Level(1.0, "assumed: the registry range's high end"),
          )),
    Sweep("time_offset", "camera-IMU time offset", "calib.time_offset_ms", "ms", (
              Level(0.0, "TUM-VI and EuRoC: hardware-synchronised (registry, sourced)"),
              Level(1.0, "assumed: between"),
              Level(2.52, REG.format("d455") + " (OpenVINS rs_d455 Kalibr time offset)"),
              Level(5.0, "assumed: the registry range's high end"),
          )),
)  # fmt: skip
SWEEP_BY_KEY = {s.key: s for s in SWEEPS}
#: The 2-D map: texture supply x model quality, at the 1-D sweeps' levels.
PAIR = ("texture", "model")
#: The emulator profile the map runs (the model sweep scales it).
MODEL = "vggt"


def world_overrides(sweep: Sweep, level: float, rig: str, scene: str = "room") -> dict[str, Any]:
    """The spec overrides that put a ``rig`` twin at ``level`` (empty for the model sweep;
    a value within 2 % of the rig's default is left out: the default world renders once)."""
    if sweep.name == "model":
        return {}
    ctx = {"rig": rig, "scene": scene}
    value = REGISTRY.level_value(sweep.name, level, ctx)
    out: dict[str, Any] = {}
    if sweep.fixed_exposure:
        ref = float(REGISTRY.value("image.ref_exposure_ms", ctx))
        light = REGISTRY.level_value("image.light", ref / float(level), ctx)
        out = {"image.exposure": "fixed", "image.light": light}
    if not _same(value, REGISTRY.value(sweep.name, ctx)) or out:
        out[sweep.name] = list(value) if isinstance(value, tuple) else value
    return out


def model_name(level: float | None) -> str:
    """The emulator model of a model-quality level (None / 1: the profile itself)."""
    return f"emulator:{MODEL}" if level is None or level == 1.0 else f"emulator:{MODEL}@{level:g}"


def default_level(sweep: Sweep, rig: str, scene: str = "room") -> float:
    """The level that is the rig's measured default (its norm for a vector parameter)."""
    import numpy as np

    if sweep.name == "model":
        return 1.0
    value = REGISTRY.value(sweep.name, {"rig": rig, "scene": scene})
    if isinstance(value, tuple):
        return float(np.linalg.norm(value))
    return float(value)


def _same(a: Any, b: Any) -> bool:
    import numpy as np

    return bool(np.allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float),
                            rtol=0.02, atol=0.0))  # fmt: skip
