"""The preintegration's compiled pieces (imu._spline_at, imu._rotate_by_half) against
closed forms: a not-a-knot cubic spline reproduces any cubic polynomial exactly, and equals
scipy's CubicSpline (an independent implementation) on data; the half-piece rotation is the
rotation by a known axis and angle."""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

from ffinit_core import imu


def test_spline_reproduces_cubics_and_matches_scipy_on_irregular_samples():
    rng = np.random.default_rng(0)
    for n in (4, 5, 9, 33):
        x = np.cumsum(rng.uniform(0.001, 0.01, n))
        x -= x[0]
        xq = np.sort(rng.uniform(x[0], x[-1], 40))
        coef = rng.standard_normal((4, 2))
        cubic = np.stack([np.polyval(coef[:, j], x) for j in range(2)], -1)
        truth = np.stack([np.polyval(coef[:, j], xq) for j in range(2)], -1)
        assert np.abs(imu._spline_at(x, cubic, xq) - truth).max() < 1e-9 * np.abs(truth).max()
        y = rng.standard_normal((n, 6))
        ref = CubicSpline(x, y)(xq)
        assert np.abs(imu._spline_at(x, y, xq) - ref).max() < 1e-12 * np.abs(ref).max()


def test_half_rotation_is_the_rotation_by_half_the_integrated_rate():
    rng = np.random.default_rng(1)
    axis = rng.standard_normal((50, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(0.0, 0.5, 50)
    angle[:5] = [0.0, 1e-12, 1e-9, 1e-6, 1e-3]
    dts = np.full(50, 0.01)
    bg = rng.standard_normal(3) * 0.01
    gyro = axis * (2.0 * angle / dts)[:, None] + bg  # 0.5 (gyro - bg) dt = angle * axis
    ba = rng.standard_normal(3) * 0.1
    v = rng.standard_normal((50, 3))
    got = imu._rotate_by_half(gyro, bg, dts, v + ba, ba)
    # Rodrigues with the axis and angle given separately
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    kxv = np.cross(axis, v)
    truth = v * c + kxv * s + axis * np.sum(axis * v, axis=1, keepdims=True) * (1 - c) + ba
    assert np.abs(got - truth).max() < 1e-13
