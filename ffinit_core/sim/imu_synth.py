"""IMU synthesis from a pose spline (DESIGN.md §8).

    w_m = w_I(t) + b_g + sigma_g / sqrt(dt) n,
    a_m = R_I_G (a_G + g_G) + b_a + sigma_a / sqrt(dt) n,      g_G = [0, 0, +9.81],
    b <- b + sigma_b sqrt(dt) n   (random walk, per sample),

with w_I and a_G the spline's closed-form derivatives at the sample time (instantaneous
samples, as a MEMS IMU's low-pass output). Noise, initial biases and the walk are switchable.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ffinit_core.sim.spline import SE3Spline
from ffinit_core.types import GRAVITY, ImuData, ImuNoise

G_G = np.array([0.0, 0.0, GRAVITY])
#: Size of the initial biases of real sensors (uniform magnitude range per axis, random sign):
#: EuRoC V2_01 shows b_g ~ [-0.002, 0.025, 0.082] rad/s, b_a ~ [-0.024, 0.121, 0.075] m/s^2.
BIAS_GYRO_RANGE = (0.002, 0.08)
BIAS_ACCEL_RANGE = (0.02, 0.12)


@dataclass
class SynthImu:
    """Synthesized measurements and the true biases at every sample (b_g, b_a [M,3])."""

    imu: ImuData
    b_g: np.ndarray
    b_a: np.ndarray


def initial_biases(rng: np.random.Generator, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis magnitudes drawn log-uniformly in the real ranges (times scale), with random
    signs. The draws do not depend on scale: scale 0.5 halves the same biases."""

    def draw(lo: float, hi: float) -> np.ndarray:
        mag = np.exp(rng.uniform(np.log(lo), np.log(hi), 3))
        return scale * mag * rng.choice([-1.0, 1.0], 3)

    return draw(*BIAS_GYRO_RANGE), draw(*BIAS_ACCEL_RANGE)


def synthesize_imu(
    spline: SE3Spline,
    t_ns: np.ndarray,
    t_origin_ns: int,
    noise: ImuNoise,
    seed: int,
    with_noise: bool = True,
    initial_bias: bool = True,
    bias_walk: bool = True,
    bias_scale: float = 1.0,
) -> SynthImu:
    """IMU samples at t_ns [M] (spline time t = (t_ns - t_origin_ns) / 1e9); bias_scale
    multiplies the initial biases (not the walk)."""
    t_s = (np.asarray(t_ns, dtype=np.int64) - t_origin_ns) / 1e9
    m = t_s.shape[0]
    dt = 1.0 / noise.rate_hz
    rng_bias = np.random.default_rng([seed, 1])
    rng_walk = np.random.default_rng([seed, 2])
    rng_white = np.random.default_rng([seed, 3])
    bg0, ba0 = initial_biases(rng_bias, bias_scale) if initial_bias else (np.zeros(3), np.zeros(3))
    b_g = np.tile(bg0, (m, 1))
    b_a = np.tile(ba0, (m, 1))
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
