"""Shared pieces of the three VI-BA variants (FF, SC, Dong-Si) built on gtsam.

Every variant has the same inertial part (paper Eq. nonlinear_system_feature):
per-keyframe states X(i) = T_G_Ii (Pose3), V(i) = v_G_Ii, B(i) (imuBias.ConstantBias, whose
vector is [b_a, b_g]); a prior on keyframe 0 that fixes only the gauge (yaw and position,
sigma 1e-5) and the biases around their linearization point; ImuFactor between consecutive
keyframes and a bias random walk between their biases. The variants differ only in their
visual factors, which their own modules add.

gtsam's Pose3 tangent is [omega, v] in the body frame: T ⊕ xi = T Exp(xi), so to first order
R' = R Exp(omega) and p' = p + R v. The custom factors' analytic Jacobians use that.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import gtsam
import numpy as np

from ffinit_core.init.records import LinearSolution, Preintegration, RefinedSolution
from ffinit_core.options import InitConfig
from ffinit_core.types import Calibration

SCALE_EPS = 1e-5  # s = eps + softplus(s~): s stays positive (paper Remark, Garg et al.)
E_Z = np.array([0.0, 0.0, 1.0])


def X(i: int) -> int:
    return gtsam.symbol("x", i)


def V(i: int) -> int:
    return gtsam.symbol("v", i)


def B(i: int) -> int:
    return gtsam.symbol("b", i)


def L(j: int) -> int:
    return gtsam.symbol("l", j)


S = gtsam.symbol("s", 0)  # all regional scales s~ as one gtsam Vector variable


def softplus_scale(s_tilde: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scales s = eps + log(1 + exp(s~)) and their derivative ds/ds~ = sigmoid(s~)."""
    st = np.asarray(s_tilde, dtype=np.float64)
    return SCALE_EPS + np.logaddexp(0.0, st), 0.5 * (1.0 + np.tanh(0.5 * st))


def inverse_softplus_scale(s: np.ndarray) -> np.ndarray:
    """s~ with softplus_scale(s~) = s (s > eps), stable for large s."""
    y = np.maximum(np.asarray(s, dtype=np.float64) - SCALE_EPS, 1e-12)
    return y + np.log(-np.expm1(-y))


def skew(a: np.ndarray) -> np.ndarray:
    """[a]x for a [...,3] -> [...,3,3]."""
    a = np.asarray(a, dtype=np.float64)
    out = np.zeros(a.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -a[..., 2], a[..., 1]
    out[..., 1, 0], out[..., 1, 2] = a[..., 2], -a[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -a[..., 1], a[..., 0]
    return out


def orthonormal(R: np.ndarray) -> np.ndarray:
    """Nearest rotation (SVD): linear-stage rotations come from products of floats."""
    U, _, Vt = np.linalg.svd(R)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def orthonormal_batch(R: np.ndarray) -> np.ndarray:
    """orthonormal of every R [N,3,3] (one batched SVD; the same numbers)."""
    U, _, Vt = np.linalg.svd(R)
    d = np.ones(R.shape[:-2] + (3,))
    d[..., 2] = np.sign(np.linalg.det(U @ Vt))
    return (U * d[..., None, :]) @ Vt


@lru_cache(maxsize=16)
def _zero_biases(n_kf: int) -> gtsam.Values:
    """B(0..N-1) all zero (a template: never modified)."""
    values = gtsam.Values()
    for i in range(n_kf):
        values.insert(B(i), gtsam.imuBias.ConstantBias())
    return values


def _bias_values(n_kf: int, bias: np.ndarray) -> gtsam.Values:
    """B(0..N-1) = bias ([b_a, b_g]) as Values: the zero template retracted by bias, which
    is exact (0 + b) and avoids Values.insert's slow overload resolution for ConstantBias."""
    delta = gtsam.VectorValues()
    for i in range(n_kf):
        delta.insert(B(i), bias)
    return _zero_biases(n_kf).retract(delta)


def robust_model(base: gtsam.noiseModel.Base, config: InitConfig) -> gtsam.noiseModel.Base:
    """Per-row robust loss: the Scalar reweight scheme weights each residual row on its own
    (the default Block scheme would weight a whole frame's factor at once, DESIGN.md §5)."""
    est = gtsam.noiseModel.mEstimator
    scheme = est.Base.ReweightScheme.Scalar
    if config.refine.robust_loss == "cauchy":
        return gtsam.noiseModel.Robust.Create(
            est.Cauchy.Create(config.refine.robust_k, scheme), base
        )
    if config.refine.robust_loss == "huber":
        return gtsam.noiseModel.Robust.Create(
            est.Huber.Create(config.refine.robust_k, scheme), base
        )
    return base


def gauge_prior_factor(
    R_G_I0: np.ndarray, p_G_I0: np.ndarray, sigma: float, is_rotation: bool = False
) -> gtsam.Factor:
    """Prior on keyframe 0's yaw and position only; roll and pitch stay free.

    Residual [e_z · Log(R R_p^T), p - p_p]: the yaw error is the rotation error's component
    about G's z axis, so the prior has exactly zero information on roll and pitch.
    R_p = orthonormal(R_G_I0), or R_G_I0 itself when the caller says it is a rotation
    already (is_rotation: add_inertial's orthonormal_batch output, saving an SVD).
    """
    R_p = np.asarray(R_G_I0, float) if is_rotation else orthonormal(R_G_I0)
    p_p = np.asarray(p_G_I0, dtype=np.float64)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        T = values.atPose3(this.keys()[0])
        R = T.rotation().matrix()
        phi = gtsam.Rot3.Logmap(gtsam.Rot3(R @ R_p.T))
        r = np.concatenate([[phi[2]], T.translation() - p_p])
        if H is not None:
            J = np.zeros((4, 6))
            # Log(Exp(phi) Exp(R_p w)) ~ phi + Jr^-1(phi) R_p w  for T' = T Exp(w).
            J[0, :3] = (gtsam.Rot3.LogmapDerivative(phi) @ R_p)[2]
            J[1:, 3:] = R
            H[0] = J
        return r

    noise = gtsam.noiseModel.Isotropic.Sigma(4, sigma)
    return gtsam.CustomFactor(noise, [X(0)], error)


def add_inertial(
    graph: gtsam.NonlinearFactorGraph,
    values: gtsam.Values,
    preint: Preintegration,
    linear: LinearSolution,
    config: InitConfig,
    calib: Calibration,
    gauge: bool = True,
) -> int:
    """Keyframe states, the keyframe-0 prior, IMU and bias random-walk factors.

    Returns the number of keyframes N. States start from the linear solution, biases from
    the preintegration's linearization point. gauge=False leaves out the keyframe-0 gauge
    prior (gauge_prior_factor; the caller adds it, or handles it itself: init/ff_problem).
    """
    n_kf = int(np.asarray(linear.R_G_Ii).shape[0])
    b_a = np.asarray(preint.bias_accel, float)
    b_g = np.asarray(preint.bias_gyro, float)
    bias0 = gtsam.imuBias.ConstantBias(b_a, b_g)
    R = orthonormal_batch(np.asarray(linear.R_G_Ii, float))
    for i in range(n_kf):
        values.insert(X(i), gtsam.Pose3(gtsam.Rot3(R[i]), linear.p_G_Ii[i]))
        values.insert(V(i), np.asarray(linear.v_G_Ii[i], dtype=np.float64))
    values.insert(_bias_values(n_kf, np.concatenate([b_a, b_g])))
    if gauge:  # R[0] is orthonormal(linear.R_G_Ii[0]), bit for bit (one batched SVD)
        sigma = config.refine.prior_yaw_pos_sigma
        graph.add(gauge_prior_factor(R[0], linear.p_G_Ii[0], sigma, is_rotation=True))
    bias_sigmas = np.array([config.refine.prior_ba_sigma] * 3 + [config.refine.prior_bg_sigma] * 3)
    graph.add(
        gtsam.PriorFactorConstantBias(B(0), bias0, gtsam.noiseModel.Diagonal.Sigmas(bias_sigmas))
    )
    noise = calib.imu_noise
    zero = gtsam.imuBias.ConstantBias()
    for i, seg in enumerate(preint.segments[: n_kf - 1]):
        graph.add(gtsam.ImuFactor(X(i), V(i), X(i + 1), V(i + 1), B(i), seg))
        sq = np.sqrt(max(seg.deltaTij(), 1e-9))
        walk = np.array([noise.accel_walk * sq] * 3 + [noise.gyro_walk * sq] * 3)
        graph.add(
            gtsam.BetweenFactorConstantBias(
                B(i), B(i + 1), zero, gtsam.noiseModel.Diagonal.Sigmas(walk)
            )
        )
    return n_kf


@dataclass
class LMOutcome:
    values: gtsam.Values
    iterations: int
    converged: bool
    error: float


#: on_iteration(iteration, cost): called with the start cost (iteration 0) and after every
#: iteration of a solver; it may raise (methods.base.Cancelled) to stop the solve.
IterationHook = Callable[[int, float], None]


def lm_iteration_hook(on_iteration: IterationHook) -> Callable[[int, float, float], None]:
    """gtsam's iterationHook(iterations, cost before, cost after), called after every outer
    LM iteration, as on_iteration sees it: the start cost as iteration 0 (with the first
    step), then the cost after each. Shared by solve_lm and the dense solver (dense_lm.py),
    so both give the same trace."""

    def hook(iteration: int, before: float, after: float) -> None:
        if iteration == 1:
            on_iteration(0, float(before))
        on_iteration(int(iteration), float(after))

    return hook


def solve_lm(
    graph: gtsam.NonlinearFactorGraph,
    values: gtsam.Values,
    config: InitConfig,
    on_iteration: IterationHook | None = None,
) -> LMOutcome:
    """Levenberg-Marquardt to a relative cost decrease of config.refine.lm_rel_tol.

    Converged means gtsam stopped on its tolerances before config.refine.lm_max_iterations.
    on_iteration gets the cost per iteration (gtsam's iterationHook); an exception it raises
    ends the solve and propagates.
    """
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(config.refine.lm_rel_tol)
    params.setAbsoluteErrorTol(1e-9)
    params.setMaxIterations(config.refine.lm_max_iterations)
    # Damping scaled by the Hessian diagonal: the scales, velocities and biases differ by
    # orders of magnitude in curvature, so one damping factor for all rejects many steps.
    params.setDiagonalDamping(True)
    if on_iteration is not None:
        params.iterationHook = lm_iteration_hook(on_iteration)
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    result = optimizer.optimize()
    iterations = int(optimizer.iterations())
    # optimizer.error() is graph.error(result), kept by the optimizer: no re-evaluation
    return LMOutcome(
        result, iterations, iterations < config.refine.lm_max_iterations, optimizer.error()
    )


def group_means(values: np.ndarray, groups: np.ndarray, n: int) -> np.ndarray:
    """Mean of ``values`` [M] per group 0..n-1 given ``groups`` [M]; NaN for an empty group
    (the per-keyframe and per-region residuals of a refinement)."""
    groups = np.asarray(groups, dtype=np.int64)
    total = np.bincount(groups, weights=np.asarray(values, float), minlength=n)[:n]
    count = np.bincount(groups, minlength=n)[:n]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def refined_solution(
    method: str,
    outcome: LMOutcome,
    n_kf: int,
    scales: np.ndarray,
    mean_residual_px: float,
    graph: gtsam.NonlinearFactorGraph,
    gravity: float,
    residual_px_frame: np.ndarray | None = None,
    residual_px_region: np.ndarray | None = None,
) -> RefinedSolution:
    """RefinedSolution from the optimized values; v_I0, g_I0 in the refined I0 frame."""
    vals = outcome.values
    poses = gtsam.utilities.extractPose3(vals)  # [N, 12]: R row-major, t (key order)
    if poses.shape[0] == n_kf:  # only X(0..N-1): read in one call
        R, p = poses[:, :9].reshape(n_kf, 3, 3), np.ascontiguousarray(poses[:, 9:])
    else:
        R = np.stack([vals.atPose3(X(i)).rotation().matrix() for i in range(n_kf)])
        p = np.stack([vals.atPose3(X(i)).translation() for i in range(n_kf)])
    v = gtsam.utilities.extractVectors(vals, "v")  # V(0..N-1) in key order
    if v.shape != (n_kf, 3):
        v = np.stack([vals.atVector(V(i)) for i in range(n_kf)])
    bias = vals.atConstantBias(B(n_kf - 1))
    return RefinedSolution(
        method=method,
        scales=np.asarray(scales, dtype=np.float64),
        R_G_Ii=R,
        p_G_Ii=p,
        v_G_Ii=v,
        b_g=np.asarray(bias.gyroscope()),
        b_a=np.asarray(bias.accelerometer()),
        v_I0=R[0].T @ v[0],
        g_I0=R[0].T @ np.array([0.0, 0.0, gravity]),
        iterations=outcome.iterations,
        converged=outcome.converged,
        mean_residual_px=float(mean_residual_px),
        graph=graph,
        values=vals,
        residual_px_frame=residual_px_frame,
        residual_px_region=residual_px_region,
    )
