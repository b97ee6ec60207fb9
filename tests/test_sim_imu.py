"""Synthesized IMU against its source trajectory (independent truth: the spline itself).

Noise-free, bias-free samples preintegrated over 0.5 s with the project's gtsam
preintegration must reproduce the spline's relative pose and velocity; with noise on, the
residuals must have the DESIGN §8 standard deviations.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOM1_GT
from scipy.spatial.transform import Rotation

from ffinit_core.imu import preintegrate_window
from ffinit_core.sim.imu_synth import BIAS_ACCEL_RANGE, BIAS_GYRO_RANGE, synthesize_imu
from ffinit_core.sim.rigs import get_rig
from ffinit_core.sim.trajectory import handheld, replay
from ffinit_core.types import GRAVITY, TUMVI_IMU_NOISE

T0_NS = 1_000_000_000_000_000_000
G_G = np.array([0.0, 0.0, GRAVITY])


def _spline(source: str):
    if source == "handheld":
        return handheld(4, 6.0, get_rig("tumvi").T_I_C[:3, :3])
    return replay(ROOM1_GT, 40.0, 6.0)


def _window_errors(imu, t_key_ns, R_G_I, p_G_I, v_G_I):
    """Max rotation [rad], alpha [m], beta [m/s] error of preintegration vs the truth."""
    pre = preintegrate_window(imu, t_key_ns)
    dt = (t_key_ns - t_key_ns[0]) / 1e9
    R0 = R_G_I[0]
    err = np.zeros(3)
    for i in range(1, len(t_key_ns)):
        dR_true = R0.inv() * R_G_I[i]
        e_rot = (Rotation.from_matrix(pre.R_I0_Ii[i]).inv() * dR_true).magnitude()
        # p_i = p_0 + v_0 dt - 1/2 g dt^2 + R_0 alpha_i ; v_i = v_0 - g dt + R_0 beta_i
        alpha = R0.inv().apply(p_G_I[i] - p_G_I[0] - v_G_I[0] * dt[i] + 0.5 * G_G * dt[i] ** 2)
        beta = R0.inv().apply(v_G_I[i] - v_G_I[0] + G_G * dt[i])
        e = [e_rot, np.linalg.norm(alpha - pre.alpha_I0[i]), np.linalg.norm(beta - pre.beta_I0[i])]
        err = np.maximum(err, e)
    return err


@pytest.mark.parametrize(
    "source", ["handheld", pytest.param("room1_replay", marks=pytest.mark.shared_data)]
)
def test_noise_free_imu_preintegrates_to_the_spline(source):
    spl = _spline(source)
    t_ns = T0_NS + np.arange(0, 1201, dtype=np.int64) * 5_000_000
    sim = synthesize_imu(spl, t_ns, T0_NS, TUMVI_IMU_NOISE, 0, False, False, False)
    worst = np.zeros(3)
    rot_total = []
    for k0 in range(0, 1100, 40):  # 28 windows of 0.5 s, 5 keyframes each
        keys = t_ns[k0 : k0 + 101 : 25]
        ts = (keys - T0_NS) / 1e9
        R = spl.rotation(ts)
        worst = np.maximum(
            worst, _window_errors(sim.imu, keys, R, spl.position(ts), spl.velocity(ts))
        )
        rot_total.append(np.degrees((R[0].inv() * R[-1]).magnitude()))
    assert np.median(rot_total) > 5.0  # the windows do move: the test is not trivial
    assert worst[0] < 1e-4, f"rotation error {worst[0]:.3g} rad"
    assert worst[1] < 1e-4, f"position error {worst[1]:.3g} m"
    assert worst[2] < 1e-3, f"velocity error {worst[2]:.3g} m/s"


def test_written_noise_free_imu_matches_written_ground_truth(sim_seq):
    """End to end through the writer and the reader: the 17-column ground truth at the IMU
    times is the truth the preintegrated IMU must reproduce."""
    seq = sim_seq(imu_noise=False, bias=False)
    gt = seq.gt
    assert np.all(gt.b_g == 0) and np.all(gt.b_a == 0)
    for k0 in (0, 150, 300):
        idx = np.arange(k0, k0 + 101, 25)
        keys = seq.imu.t_ns[idx]
        j = np.searchsorted(gt.t_ns, keys)
        assert np.array_equal(gt.t_ns[j], keys)  # ground truth sampled on the IMU times
        R = Rotation.from_quat(gt.q_G_I[j])
        err = _window_errors(seq.imu, keys, R, gt.p_G_I[j], gt.v_G_I[j])
        assert err[0] < 1e-4 and err[1] < 1e-4 and err[2] < 1e-3, err


def test_noise_and_bias_statistics_follow_the_densities():
    spl = handheld(1, 12.0, get_rig("tumvi").T_I_C[:3, :3])
    n = TUMVI_IMU_NOISE
    t_ns = T0_NS + np.arange(0, 2401, dtype=np.int64) * 5_000_000
    ts = (t_ns - T0_NS) / 1e9
    sim = synthesize_imu(spl, t_ns, T0_NS, n, 7, True, True, True)
    w_true = spl.omega_body(ts)
    a_true = spl.rotation(ts).inv().apply(spl.acceleration(ts) + G_G)
    dt = 1.0 / n.rate_hz
    std_g = np.std(sim.imu.gyro - w_true - sim.b_g)
    std_a = np.std(sim.imu.accel - a_true - sim.b_a)
    assert std_g == pytest.approx(n.gyro_noise / np.sqrt(dt), rel=0.05)
    assert std_a == pytest.approx(n.accel_noise / np.sqrt(dt), rel=0.05)
    step_g = np.std(np.diff(sim.b_g, axis=0))
    step_a = np.std(np.diff(sim.b_a, axis=0))
    assert step_g == pytest.approx(n.gyro_walk * np.sqrt(dt), rel=0.05)
    assert step_a == pytest.approx(n.accel_walk * np.sqrt(dt), rel=0.05)
    bg0, ba0 = np.abs(sim.b_g[0]), np.abs(sim.b_a[0])
    assert np.all((bg0 >= BIAS_GYRO_RANGE[0]) & (bg0 <= BIAS_GYRO_RANGE[1]))
    assert np.all((ba0 >= BIAS_ACCEL_RANGE[0]) & (ba0 <= BIAS_ACCEL_RANGE[1]))


def test_bias_scale_multiplies_the_same_initial_biases():
    spl = handheld(1, 2.0, get_rig("tumvi").T_I_C[:3, :3])
    t_ns = T0_NS + np.arange(0, 401, dtype=np.int64) * 5_000_000
    full = synthesize_imu(spl, t_ns, T0_NS, TUMVI_IMU_NOISE, 7, False, True, False)
    part = synthesize_imu(spl, t_ns, T0_NS, TUMVI_IMU_NOISE, 7, False, True, False, 0.9)
    np.testing.assert_allclose(part.b_g, 0.9 * full.b_g, rtol=1e-12)
    np.testing.assert_allclose(part.b_a, 0.9 * full.b_a, rtol=1e-12)
    # the measurements carry exactly the scaled biases (no noise, no walk)
    np.testing.assert_allclose(part.imu.gyro - full.imu.gyro, -0.1 * full.b_g, atol=1e-12)
    np.testing.assert_allclose(part.imu.accel - full.imu.accel, -0.1 * full.b_a, atol=1e-12)


def test_level_imu_at_rest_reads_plus_g_on_z():
    """A constant spline (at rest, level) gives gyro 0 and accel [0, 0, +9.81] (DESIGN §3)."""
    from ffinit_core.sim.spline import SE3Spline

    spl = SE3Spline(0.0, 0.1, Rotation.identity(6), np.tile([1.0, 2.0, 1.5], (6, 1)))
    t_ns = T0_NS + np.arange(0, 41, dtype=np.int64) * 5_000_000
    sim = synthesize_imu(spl, t_ns, T0_NS, TUMVI_IMU_NOISE, 0, False, False, False)
    np.testing.assert_allclose(sim.imu.gyro, 0.0, atol=1e-12)
    np.testing.assert_allclose(sim.imu.accel, np.tile([0.0, 0.0, GRAVITY], (41, 1)), atol=1e-12)
