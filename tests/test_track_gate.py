"""The tracker's χ² gate and its solver fallback against closed forms (issue 25).

- projection Jacobians against central finite differences of the pinhole projection, in
  gtsam's Pose3 tangent (R Exp(δθ), p + R δp) of the IMU pose;
- the gate at a known Mahalanobis distance (χ²_2(0.95) = 5.9915, OpenVINS's table value);
- the gate covariance's measurement update against the information form, its propagation
  against the constant-velocity closed form;
- gtsam's Cholesky throwing on a positive definite 2-keyframe graph (b_g prior σ 0.1 rad/s
  against a random walk of 7e-6 rad/s per keyframe: its 2^12 pivot-ratio test), the
  solver going on with QR, and the marginal of keyframe 0 equal to the prior (the IMU factor
  alone adds no information on keyframe 0).
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ffinit_core.imu import combined_params, preintegrate
from ffinit_core.track.gate import CHI2_95_2DOF, GateCovariance, chi2_gate, project
from ffinit_core.track.smoother import B, V, X, joint_prior
from ffinit_core.track.solver import QR, FixedLagSolver
from ffinit_core.types import ImuData, ImuNoise

K = np.array([[310.0, 0, 259.0], [0, 305.0, 196.0], [0, 0, 1]])


def _pose(rotvec, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Rotation.from_rotvec(rotvec).as_matrix(), p
    return T


def test_projection_jacobians_match_finite_differences():
    rng = np.random.default_rng(0)
    T_G_I = _pose([0.2, -0.4, 1.1], [0.5, -1.0, 1.4])
    T_I_C = _pose([-1.5, 0.1, -1.6], [0.02, -0.06, 0.01])
    T_G_C = T_G_I @ T_I_C
    P = T_G_C[:3, :3] @ np.c_[rng.uniform(-1, 1, (5, 2)), rng.uniform(1.5, 4, 5)].T
    P = P.T + T_G_C[:3, 3]  # points in front of the camera
    uv, z, A, Bm = project(T_G_I, T_I_C, K, P)
    assert np.all(z > 1.0)
    h = 1e-6
    for j in range(6):  # pose tangent
        d = np.zeros(6)
        d[j] = h
        Tp = gtsam.Pose3(T_G_I).retract(d).matrix()
        Tm = gtsam.Pose3(T_G_I).retract(-d).matrix()
        num = (project(Tp, T_I_C, K, P)[0] - project(Tm, T_I_C, K, P)[0]) / (2 * h)
        np.testing.assert_allclose(A[:, :, j], num, rtol=1e-5, atol=1e-4)
    for j in range(3):  # point
        d = np.zeros(3)
        d[j] = h
        num = (project(T_G_I, T_I_C, K, P + d)[0] - project(T_G_I, T_I_C, K, P - d)[0]) / (2 * h)
        np.testing.assert_allclose(Bm[:, :, j], num, rtol=1e-5, atol=1e-4)


def test_the_gate_passes_below_chi2_95_and_refuses_above():
    rng = np.random.default_rng(1)
    A, Bm = rng.normal(size=(2, 2, 6)), rng.normal(size=(2, 2, 3))
    cov_T, cov_P = np.diag([1e-4] * 3 + [1e-3] * 3), np.tile(np.eye(3) * 1e-3, (2, 1, 1))
    S = A @ cov_T @ A.transpose(0, 2, 1) + Bm @ cov_P @ Bm.transpose(0, 2, 1) + 4.0 * np.eye(2)
    u = np.array([0.6, 0.8])  # unit direction; r = chol(S) (d u) has r' S^-1 r = d^2
    dist = np.sqrt(np.array([0.99, 1.01]) * CHI2_95_2DOF)
    r = np.stack([np.linalg.cholesky(S[i]) @ (d * u) for i, d in enumerate(dist)])
    ok, S_out = chi2_gate(r, A, Bm, cov_T, cov_P, sigma_px=2.0, multiplier=1.0)
    np.testing.assert_allclose(S_out, S, rtol=1e-12)
    assert ok.tolist() == [True, False]
    ok, _ = chi2_gate(r, A, Bm, cov_T, cov_P, sigma_px=2.0, multiplier=1.05)
    assert ok.tolist() == [True, True]


def test_the_measurement_update_is_the_information_form():
    rng = np.random.default_rng(2)
    M = rng.normal(size=(15, 15))
    g = GateCovariance(M @ M.T * 1e-3 + np.eye(15) * 1e-4, np.eye(3))
    P0 = g.P.copy()
    A = rng.normal(size=(7, 2, 6))
    S = np.tile(np.eye(2), (7, 1, 1)) * rng.uniform(0.5, 2.0, (7, 1, 1))
    g.update(A, S)
    H = np.zeros((14, 15))
    H[:, :6] = A.reshape(14, 6)
    W = np.kron(np.eye(7), np.eye(2)) / np.repeat(S[:, 0, 0], 2)
    want = np.linalg.inv(np.linalg.inv(P0) + H.T @ W @ H)
    np.testing.assert_allclose(g.P, want, rtol=1e-8, atol=1e-14)


def test_the_propagation_moves_position_with_velocity():
    """A level IMU at rest reading +g, no rotation, over dt: δp_k = δp + dt δv (body frame =
    world here), δv_k = δv, the biases unchanged; the noise is the preintegration's."""
    n, dt_ns = 21, 5_000_000
    imu = ImuData(np.arange(n, dtype=np.int64) * dt_ns, np.zeros((n, 3)),
                  np.tile([0.0, 0.0, 9.81], (n, 1)))  # fmt: skip
    params = combined_params(ImuNoise(1e-4, 1e-5, 1e-3, 1e-4))
    pim = preintegrate(imu, 0, int(imu.t_ns[-1]), np.zeros(3), np.zeros(3), params)
    dt = imu.t_ns[-1] * 1e-9
    g = GateCovariance(np.zeros((15, 15)), np.eye(3))
    g.P[6:9, 6:9] = np.eye(3) * 0.01  # velocity variance only
    g.predict(pim, gtsam.NavState(gtsam.Pose3(), np.zeros(3)), gtsam.imuBias.ConstantBias())
    Q = pim.preintMeasCov()
    np.testing.assert_allclose(g.P[3:6, 3:6], np.eye(3) * 0.01 * dt**2 + Q[3:6, 3:6], rtol=1e-4)
    np.testing.assert_allclose(g.P[3:6, 6:9], np.eye(3) * 0.01 * dt + Q[3:6, 6:9], rtol=1e-4)
    np.testing.assert_allclose(g.P[6:9, 6:9], np.eye(3) * 0.01 + Q[6:9, 6:9], rtol=1e-4)


def _two_keyframes(sigma_bg: float):
    imu = ImuData(np.arange(21, dtype=np.int64) * 5_000_000, np.tile([0.1, -0.2, 0.05], (21, 1)),
                  np.tile([0.3, 0.0, 9.81], (21, 1)))  # fmt: skip
    # TUM-VI's densities (twin_room3 sensor.yaml): b_g random walk 7e-6 rad/s over 0.1 s
    pim = preintegrate(imu, 0, int(imu.t_ns[-1]), np.zeros(3), np.zeros(3),
                       combined_params(ImuNoise(1.6e-4, 2.2e-5, 2.8e-3, 8.6e-4)))  # fmt: skip
    cov = np.diag(np.r_[[0.03] * 3, [0.01] * 3, [0.5] * 3, [sigma_bg] * 3, [0.5] * 3] ** 2)
    pose, v, bias = gtsam.Pose3(), np.array([0.5, 0.2, 0.0]), gtsam.imuBias.ConstantBias()
    graph = gtsam.NonlinearFactorGraph()
    graph.add(joint_prior(pose, v, bias, cov))
    graph.add(gtsam.CombinedImuFactor(X(0), V(0), X(1), V(1), B(0), B(1), pim))
    values = gtsam.Values()
    values.insert(X(0), pose)
    values.insert(V(0), v)
    values.insert(B(0), bias)
    pred = pim.predict(gtsam.NavState(pose, v), bias)
    values.insert(X(1), pred.pose())
    values.insert(V(1), pred.velocity())
    values.insert(B(1), bias)
    stamps = {X(0): 0.0, V(0): 0.0, B(0): 0.0, X(1): 0.1, V(1): 0.1, B(1): 0.1}
    return graph, values, stamps, cov


def test_cholesky_throws_on_a_loose_bg_prior_and_qr_goes_on():
    graph, values, stamps, cov = _two_keyframes(sigma_bg=0.1)
    hessian = graph.linearize(values).hessian()[0]
    assert np.linalg.eigvalsh(hessian)[0] > 0  # positive definite: not a rank problem
    with pytest.raises(RuntimeError, match="ndetermin"):
        FixedLagSolver(1.5, 0.01, fallback=False).update(graph, values, stamps)
    solver = FixedLagSolver(1.5, 0.01)
    solver.update(graph, values, stamps)
    assert solver.factorization == QR and solver.fallbacks == 1
    marg = solver.smoother.marginalCovariance(B(0))
    ba_bg = np.r_[12:15, 9:12]
    np.testing.assert_allclose(marg, cov[np.ix_(ba_bg, ba_bg)], rtol=1e-6, atol=1e-12)


def test_a_tight_bg_prior_stays_on_cholesky():
    graph, values, stamps, _ = _two_keyframes(sigma_bg=0.01)
    solver = FixedLagSolver(1.5, 0.01)
    solver.update(graph, values, stamps)
    assert solver.fallbacks == 0 and solver.factorization == "CHOLESKY"
