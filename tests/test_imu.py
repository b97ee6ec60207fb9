"""Preintegration against closed-form motions."""

import numpy as np
from scipy.spatial.transform import Rotation

from ffinit_core.imu import preintegrate_window, rotation_angle_deg
from ffinit_core.types import ImuData

G = 9.81


def _constant_imu(gyro, accel, duration=1.0, rate=200.0, t0=10**9):
    n = int(duration * rate) + 1
    t_ns = t0 + np.round(np.arange(n) / rate * 1e9).astype(np.int64)
    return ImuData(t_ns, np.tile(gyro, (n, 1)), np.tile(accel, (n, 1)))


def test_level_imu_at_rest_cancels_gravity():
    imu = _constant_imu([0, 0, 0], [0, 0, G])
    kf = imu.t_ns[0] + np.array([0, 125, 250, 500], dtype=np.int64) * 10**6
    pre = preintegrate_window(imu, kf)
    g_I0 = np.array([0, 0, G])
    for i, dt in enumerate(pre.dt_s):
        p = -0.5 * g_I0 * dt**2 + pre.alpha_I0[i]
        v = -g_I0 * dt + pre.beta_I0[i]
        assert np.allclose(p, 0, atol=1e-12) and np.allclose(v, 0, atol=1e-12)
        assert np.allclose(pre.R_I0_Ii[i], np.eye(3), atol=1e-12)


def test_circular_motion_matches_closed_form():
    # Body on a circle of radius r at yaw rate w, x axis pointing radially outwards:
    # constant gyro [0,0,w], constant specific force [-w^2 r, 0, g] in the body frame.
    r, w = 1.5, 1.2
    imu = _constant_imu([0, 0, w], [-(w**2) * r, 0, G])
    kf = imu.t_ns[0] + np.linspace(0, 500, 5).astype(np.int64) * 10**6
    pre = preintegrate_window(imu, kf)
    v_I0 = np.array([0.0, r * w, 0.0])
    g_I0 = np.array([0.0, 0.0, G])
    for i, dt in enumerate(pre.dt_s):
        p_true = r * np.array([np.cos(w * dt) - 1.0, np.sin(w * dt), 0.0])
        v_true = r * w * np.array([-np.sin(w * dt), np.cos(w * dt), 0.0])
        R_true = Rotation.from_rotvec([0, 0, w * dt]).as_matrix()
        p = v_I0 * dt - 0.5 * g_I0 * dt**2 + pre.alpha_I0[i]
        v = v_I0 - g_I0 * dt + pre.beta_I0[i]
        assert np.abs(p - p_true).max() < 1e-5  # midpoint rule at 200 Hz: ~3e-6 m
        assert np.abs(v - v_true).max() < 1e-5
        assert np.abs(pre.R_I0_Ii[i] - R_true).max() < 1e-9
    assert len(pre.segments) == 4


def test_keyframes_between_samples_are_interpolated():
    # Keyframe times off the 200 Hz grid must still give the exact constant-rate rotation.
    imu = _constant_imu([0.3, -0.2, 0.5], [0, 0, G])
    kf = imu.t_ns[0] + np.array([1_234_567, 251_000_000, 433_333_333], dtype=np.int64)
    pre = preintegrate_window(imu, kf)
    w = np.array([0.3, -0.2, 0.5])
    for i, dt in enumerate(pre.dt_s):
        R_true = Rotation.from_rotvec(w * dt).as_matrix()
        assert np.abs(pre.R_I0_Ii[i] - R_true).max() < 1e-9


def test_rotation_angle_is_rate_times_time():
    imu = _constant_imu([0.0, 0.6, 0.8], [0, 0, G])  # |w| = 1 rad/s
    t0 = int(imu.t_ns[0])
    angle = rotation_angle_deg(imu, t0, t0 + 500_000_000)
    assert abs(angle - np.degrees(0.5)) < 1e-9
    # A known gyro bias is removed before integrating.
    assert rotation_angle_deg(imu, t0, t0 + 500_000_000, np.array([0.0, 0.6, 0.8])) < 1e-9
