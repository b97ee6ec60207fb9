"""IMU synthesis from a pose spline (DESIGN.md §8).

    w_m = w_I(t) + b_g + sigma_g / sqrt(dt) n,
    a_m = R_I_G (a_G + g_G) + b_a + sigma_a / sqrt(dt) n,      g_G = [0, 0, +9.81],
    b <- b + sigma_b sqrt(dt) n   (random walk, per sample),

with w_I and a_G the spline's closed-form derivatives at the sample time (instantaneous
samples, as a MEMS IMU's low-pass output). Noise, biases and the walk are switchable. The
biases are not drawn: a rig's are the calibration registry's (``imu.gyro_bias``,
``imu.accel_bias``: a device's constants, sourced), a replayed EuRoC sequence's those of its
ground-truth file at every sample (``groundtruth_biases``, measured).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ffinit_core.sim.spline import SE3Spline
from ffinit_core.types import GRAVITY, ImuData, ImuNoise

G_G = np.array([0.0, 0.0, GRAVITY])


@dataclass
class SynthImu:
    """Synthesized measurements and the true biases at every sample (b_g, b_a [M,3])."""

    imu: ImuData
    b_g: np.ndarray
    b_a: np.ndarray


def groundtruth_biases(gt_t_ns: np.ndarray, b: np.ndarray, t_ns: np.ndarray) -> np.ndarray:
    """A ground-truth file's bias columns b [K,3] at its times gt_t_ns [K], linearly
    interpolated at t_ns [M] (held at the ends): the measured bias history of a sequence."""
    x = np.asarray(gt_t_ns, dtype=np.int64)
    t = (np.asarray(t_ns, dtype=np.int64) - x[0]).astype(np.float64)
    xf = (x - x[0]).astype(np.float64)
    return np.stack([np.interp(t, xf, b[:, k]) for k in range(3)], axis=1)


def synthesize_imu(
    spline: SE3Spline,
    t_ns: np.ndarray,
    t_origin_ns: int,
    noise: ImuNoise,
    seed: int,
    with_noise: bool = True,
    bias_g: np.ndarray | None = None,
    bias_a: np.ndarray | None = None,
    bias_walk: bool = True,
) -> SynthImu:
    """IMU samples at t_ns [M] (spline time t = (t_ns - t_origin_ns) / 1e9). bias_g, bias_a:
    the true biases before the walk, constant [3] or per sample [M,3] (None: zero); the walk
    (noise densities of noise) is added on top when bias_walk."""
    t_s = (np.asarray(t_ns, dtype=np.int64) - t_origin_ns) / 1e9
    m = t_s.shape[0]
    dt = 1.0 / noise.rate_hz
    rng_walk = np.random.default_rng([seed, 2])
    rng_white = np.random.default_rng([seed, 3])
    b_g = np.broadcast_to(np.zeros(3) if bias_g is None else np.asarray(bias_g, float), (m, 3))
    b_a = np.broadcast_to(np.zeros(3) if bias_a is None else np.asarray(bias_a, float), (m, 3))
    b_g, b_a = b_g.copy(), b_a.copy()
    if bias_walk:
        steps_g = noise.gyro_walk * np.sqrt(dt) * rng_walk.standard_normal((m, 3))
        steps_a = noise.accel_walk * np.sqrt(dt) * rng_walk.standard_normal((m, 3))
        steps_g[0] = steps_a[0] = 0.0
        b_g = b_g + np.cumsum(steps_g, axis=0)
        b_a = b_a + np.cumsum(steps_a, axis=0)
    R_G_I = spline.rotation(t_s)
    gyro = spline.omega_body(t_s) + b_g
    accel = R_G_I.inv().apply(spline.acceleration(t_s) + G_G) + b_a
    if with_noise:
        gyro = gyro + noise.gyro_noise / np.sqrt(dt) * rng_white.standard_normal((m, 3))
        accel = accel + noise.accel_noise / np.sqrt(dt) * rng_white.standard_normal((m, 3))
    imu = ImuData(np.asarray(t_ns, dtype=np.int64), gyro, accel)
    return SynthImu(imu, b_g, b_a)
