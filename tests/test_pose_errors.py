"""The emulated map's trajectory drift (models/pose_errors.py) against closed forms."""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial.transform import Rotation

from ffinit_core.models.pose_errors import perturb_poses, trajectory_drift
from ffinit_core.models.profiles import EmulatorProfile

T_NS = np.linspace(0, 500_000_000, 5).astype(np.int64)  # 5 keyframes over 0.5 s


def _spin(w: float):
    """R_C0_C of a camera turning at w rad/s about z."""
    return lambda t: Rotation.from_rotvec(
        np.outer((np.asarray(t) - T_NS[0]) * 1e-9, [0.0, 0.0, w])
    ).as_matrix()


def test_acceleration_drift_is_a_camera_frame_bias():
    """A constant camera-frame acceleration a, double integrated while the camera turns at w
    about z: x = a (1 - cos wt) / w^2, y = a (wt - sin wt) / w^2 (closed form)."""
    prof = EmulatorProfile(drift_quad_rel=0.01)
    w, depth = 2.0, 3.0
    _, dp = trajectory_drift(prof, np.random.default_rng(4), T_NS, depth, _spin(w))
    a = np.random.default_rng(4).standard_normal(9)[6:] * 2 * 0.01 * depth / 0.5**2
    t = (T_NS - T_NS[0]) * 1e-9
    c, s = (1 - np.cos(w * t)) / w**2, (w * t - np.sin(w * t)) / w**2
    expect = np.stack([a[0] * c - a[1] * s, a[0] * s + a[1] * c, a[2] * t**2 / 2], axis=1)
    np.testing.assert_allclose(dp, expect, atol=2e-6 * depth)
    assert np.abs(dp[-1]).max() > 1e-3  # the drift is there (cm at the window's end)


def test_sizes_at_the_window_end_whatever_the_span():
    """The profile gives the drift's std at the last keyframe: the same for 0.5 s and 2 s
    windows (a still camera: rotation angle per axis and position per axis)."""
    prof = EmulatorProfile(drift_rot_deg=0.6, drift_lin_rel=0.002, drift_quad_rel=0.01)
    still = lambda t: np.broadcast_to(np.eye(3), (len(t), 3, 3))  # noqa: E731
    for span in (0.5, 2.0):
        t_ns = (T_NS * (span / 0.5)).astype(np.int64)
        rng = np.random.default_rng(0)
        ends = [trajectory_drift(prof, rng, t_ns, 1.0, still) for _ in range(4000)]
        ang = np.degrees([Rotation.from_matrix(r[-1]).as_rotvec() for r, _ in ends])
        pos = np.array([p[-1] for _, p in ends])
        np.testing.assert_allclose(ang.std(axis=0), 0.6, rtol=0.05)
        np.testing.assert_allclose(pos.std(axis=0), np.hypot(0.002, 0.01), rtol=0.05)


def test_no_drift_draws_nothing_and_frame0_stays_exact():
    """Without drift the generator is not touched (profiles without it keep their maps bit for
    bit); with it, frame 0 is the map's reference and stays exact."""
    R = Rotation.random(5, random_state=1).as_matrix()
    p = np.random.default_rng(2).standard_normal((5, 3))
    rng = np.random.default_rng(3)
    R1, p1 = perturb_poses(EmulatorProfile(), rng, T_NS, R, p, None, 2.0, _spin(1.0))
    assert np.array_equal(R1, R) and np.array_equal(p1, p)
    assert rng.standard_normal() == np.random.default_rng(3).standard_normal()
    prof = dataclasses.replace(EmulatorProfile(), drift_rot_deg=1.0, drift_quad_rel=0.01)
    R2, p2 = perturb_poses(prof, rng, T_NS, R, p, None, 2.0, _spin(1.0))
    assert np.allclose(R2[0], R[0]) and np.allclose(p2[0], p[0])
    assert not np.allclose(R2[1:], R[1:]) and not np.allclose(p2[1:], p[1:])
