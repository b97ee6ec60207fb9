"""Synthesized IMU against its source trajectory (independent truth: the spline itself).

Noise-free, bias-free samples preintegrated over 0.5 s with the project's gtsam
preintegration must reproduce the spline's relative pose and velocity; with noise on, the
residuals must have the DESIGN §8 standard deviations.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import ROOM1_GT
from scipy.spatial.transform import Rotation

from ffinit_core.imu import preintegrate_window
from ffinit_core.sim.generate import spec_imu
from ffinit_core.sim.imu_synth import synthesize_imu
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
    sim = synthesize_imu(spl, t_ns, T0_NS, TUMVI_IMU_NOISE, 0, False, None, None, False)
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
    b_g0, b_a0 = np.array([0.01, -0.02, 0.03]), np.array([-0.05, 0.1, 0.02])
    sim = synthesize_imu(spl, t_ns, T0_NS, n, 7, True, b_g0, b_a0, True)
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
    np.testing.assert_array_equal(sim.b_g[0], b_g0)  # the walk starts at the given bias
    np.testing.assert_array_equal(sim.b_a[0], b_a0)


def test_given_biases_enter_the_measurements_exactly():
    spl = handheld(1, 2.0, get_rig("tumvi").T_I_C[:3, :3])
    t_ns = T0_NS + np.arange(0, 401, dtype=np.int64) * 5_000_000
    none = synthesize_imu(spl, t_ns, T0_NS, TUMVI_IMU_NOISE, 7, False, None, None, False)
    b_g, b_a = np.array([0.002, -0.01, 0.05]), np.array([0.1, -0.03, 0.07])
    some = synthesize_imu(spl, t_ns, T0_NS, TUMVI_IMU_NOISE, 7, False, b_g, b_a, False)
    np.testing.assert_allclose(some.imu.gyro - none.imu.gyro, np.tile(b_g, (401, 1)), atol=1e-12)
    np.testing.assert_allclose(some.imu.accel - none.imu.accel, np.tile(b_a, (401, 1)),
                               atol=1e-12)  # fmt: skip


def _replay_spec(rig: str, gt: Path, start_s: float) -> dict:
    return {"rig": rig, "scene": "room", "duration_s": 1.0,
            "trajectory": {"type": "replay", "gt_file": str(gt), "start_s": start_s},
            "imu": {"noise": False, "initial_bias": True, "bias_walk": False}}  # fmt: skip


def test_euroc_twin_biases_are_the_ground_truth_files():
    """EuRoC V1_02's ground truth (200 Hz, bias columns) gives the twin its biases: at every
    IMU sample, the nearest ground-truth row (within 1 us: the file's stamps jitter by a few
    hundred ns around the 5 ms grid; its biases change by < 1e-5 per second)."""
    gt_file = ROOM1_GT.parents[1] / "euroc_gt" / "V1_02_medium.csv"
    rows = np.loadtxt(gt_file, delimiter=",", comments="#")
    t_rows = np.loadtxt(gt_file, delimiter=",", comments="#", usecols=0, dtype=np.int64)
    sim = spec_imu(_replay_spec("euroc", gt_file, 30.0))
    t = sim.imu.t_ns
    hi = np.minimum(np.searchsorted(t_rows, t), len(rows) - 1)
    idx = np.where(np.abs(t_rows[hi] - t) <= np.abs(t_rows[hi - 1] - t), hi, hi - 1)
    on_row = np.abs(t_rows[idx] - t) <= 1000
    assert on_row.sum() > 150, on_row.sum()
    np.testing.assert_allclose(sim.b_g[on_row], rows[idx[on_row], 11:14], atol=1e-9)
    np.testing.assert_allclose(sim.b_a[on_row], rows[idx[on_row], 14:17], atol=1e-9)
    # V1_02 at 30 s: b_g ~ [-0.0022, 0.0207, 0.0758] rad/s (EuRoC's ADIS16448, raw)
    assert 0.07 < np.linalg.norm(sim.b_g[0]) < 0.09


def test_tumvi_and_d455_biases_are_the_sourced_figures():
    """TUM-VI: basalt's calibration of the TUM-VI calibrated IMU data (data/
    tumvi_512_eucm_calib.json calib_gyro_bias / calib_accel_bias); D455: a BMI055 unit's
    librealsense calibration (issue #6030). Constants of the device: every sequence."""
    sim = spec_imu(_replay_spec("tumvi", ROOM1_GT, 20.0))
    np.testing.assert_allclose(sim.b_g[0], [-7.403817898158015e-05, 2.4090695654577384e-06,
                                            -1.847724206614636e-05], rtol=1e-12)  # fmt: skip
    np.testing.assert_allclose(sim.b_a[-1], [-0.0011791549110128743, -0.007714616665106584,
                                             6.733124206236036e-05], rtol=1e-12)  # fmt: skip
    d455 = spec_imu({"rig": "d455", "duration_s": 1.0, "trajectory": {"type": "figure_eight"},
                     "imu": {"noise": False, "bias_walk": False}})  # fmt: skip
    np.testing.assert_allclose(d455.b_g[0], [-0.0012983011651379107, -0.0012028620427323353,
                                             4.881655968290166e-05], rtol=1e-12)  # fmt: skip
    np.testing.assert_allclose(d455.b_a[0], [-0.03024129862536047, -0.1153773358162399,
                                             0.08777283557915627], rtol=1e-12)  # fmt: skip
    off = spec_imu(
        {
            "rig": "d455",
            "duration_s": 1.0,
            "trajectory": {"type": "figure_eight"},
            "imu": {"noise": False, "bias_walk": False, "initial_bias": False},
        }
    )
    np.testing.assert_array_equal(off.b_g, 0.0)


def test_level_imu_at_rest_reads_plus_g_on_z():
    """A constant spline (at rest, level) gives gyro 0 and accel [0, 0, +9.81] (DESIGN §3)."""
    from ffinit_core.sim.spline import SE3Spline

    spl = SE3Spline(0.0, 0.1, Rotation.identity(6), np.tile([1.0, 2.0, 1.5], (6, 1)))
    t_ns = T0_NS + np.arange(0, 41, dtype=np.int64) * 5_000_000
    sim = synthesize_imu(spl, t_ns, T0_NS, TUMVI_IMU_NOISE, 0, False, None, None, False)
    np.testing.assert_allclose(sim.imu.gyro, 0.0, atol=1e-12)
    np.testing.assert_allclose(sim.imu.accel, np.tile([0.0, 0.0, GRAVITY], (41, 1)), atol=1e-12)
