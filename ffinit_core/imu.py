"""IMU preintegration between keyframes (gtsam) and the excitation measure of a window.

Preintegration follows gtsam's convention with ``PreintegrationParams.MakeSharedU(g)``
(gravity along -z of G, the accelerometer measuring specific force, a level IMU at rest
reading +g on z). From keyframe 0 to keyframe i it gives

    R_I0_Ii = ΔR_0i,   beta_I0 = Δv_0i,   alpha_I0 = Δp_0i,

the rotation, velocity and position deltas without gravity, expressed in I0, so that

    p_I0_Ii = v_I0 Δt - ½ g_I0 Δt² + alpha_I0,    v_I0_Ii = v_I0 - g_I0 Δt + beta_I0,

with g_I0 = R_I0_G g_G and g_G = [0, 0, +9.81] (DESIGN.md §3).

Measurements are integrated piecewise on the union of the sample times and the requested
times. By default (SUBSTEPS = 2) every such interval is cut into SUBSTEPS pieces, each
integrated with the gyro and accelerometer values read at its middle from a cubic spline
through the samples; with substeps = 1 a piece is one interval and its value the mean of the
(linearly interpolated) measurements at its two ends. Either way the acceleration is taken
at the piece's middle orientation: a midpoint rule (see _pieces and preintegrate).
"""

from __future__ import annotations

import gtsam
import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from ffinit_core.errors import DataError
from ffinit_core.types import GRAVITY, NS_PER_S, ImuData, ImuNoise, Preintegration

#: Pieces per IMU sample interval (see _pieces). On the simulated handheld motion 2 cuts
#: the linear-stage gravity error of a perfect model 6x (median 0.0094 -> 0.0014 deg);
#: more pieces gain nothing further there and cost one gtsam call each.
SUBSTEPS = 2


def imu_params(noise: ImuNoise, gravity: float = GRAVITY) -> gtsam.PreintegrationParams:
    """gtsam parameters: continuous-time noise densities squared, gravity along -z of G."""
    params = gtsam.PreintegrationParams.MakeSharedU(gravity)
    params.setGyroscopeCovariance(np.eye(3) * noise.gyro_noise**2)
    params.setAccelerometerCovariance(np.eye(3) * noise.accel_noise**2)
    params.setIntegrationCovariance(np.eye(3) * 1e-8)
    return params


def combined_params(
    noise: ImuNoise, gravity: float = GRAVITY
) -> gtsam.PreintegrationCombinedParams:
    """CombinedImuFactor parameters (the tracker's): imu_params' densities plus the bias
    random-walk densities squared, so the bias walk lives inside the IMU factor."""
    params = gtsam.PreintegrationCombinedParams.MakeSharedU(gravity)
    params.setGyroscopeCovariance(np.eye(3) * noise.gyro_noise**2)
    params.setAccelerometerCovariance(np.eye(3) * noise.accel_noise**2)
    params.setBiasOmegaCovariance(np.eye(3) * noise.gyro_walk**2)
    params.setBiasAccCovariance(np.eye(3) * noise.accel_walk**2)
    params.setIntegrationCovariance(np.eye(3) * 1e-8)
    return params


def _pieces(
    imu: ImuData, t0_ns: int, t1_ns: int, substeps: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Piece boundaries in [t0, t1] and the midpoint gyro / accel of every piece.

    With substeps = 1 the pieces are the sample intervals and a piece's value is the mean of
    its two ends. With substeps > 1 every interval is cut into that many pieces and the
    measurements are read at each piece's middle from a cubic spline through the samples:
    the integration error then shrinks by about substeps^2 on smooth motion.
    """
    if len(imu) < 2 or t0_ns < imu.t_ns[0] or t1_ns > imu.t_ns[-1]:
        raise DataError(
            "imu0/data.csv",
            None,
            f"IMU samples covering [{t0_ns}, {t1_ns}] ns",
            f"{len(imu)} samples" + (f" from {imu.t_ns[0]} to {imu.t_ns[-1]}" if len(imu) else ""),
        )
    inner = imu.t_ns[(imu.t_ns > t0_ns) & (imu.t_ns < t1_ns)]
    knots = np.concatenate([[t0_ns], inner, [t1_ns]]).astype(np.int64)
    if substeps <= 1 or len(imu) < 4:
        ts = (knots - imu.t_ns[0]) / NS_PER_S
        t_imu = (imu.t_ns - imu.t_ns[0]) / NS_PER_S
        gyro = np.stack([np.interp(ts, t_imu, imu.gyro[:, k]) for k in range(3)], -1)
        accel = np.stack([np.interp(ts, t_imu, imu.accel[:, k]) for k in range(3)], -1)
        return knots, 0.5 * (gyro[1:] + gyro[:-1]), 0.5 * (accel[1:] + accel[:-1])
    # Cubic spline through the samples around the interval (3 beyond each end).
    i0 = max(int(np.searchsorted(imu.t_ns, t0_ns, side="right")) - 4, 0)
    i1 = min(int(np.searchsorted(imu.t_ns, t1_ns, side="left")) + 4, len(imu))
    t_ref = imu.t_ns[i0]
    spline = CubicSpline(
        (imu.t_ns[i0:i1] - t_ref) / NS_PER_S, np.hstack([imu.gyro[i0:i1], imu.accel[i0:i1]])
    )
    frac = np.arange(substeps + 1) / substeps
    fine = knots[:-1, None] + np.round(np.diff(knots)[:, None] * frac[None, :]).astype(np.int64)
    fine = np.unique(np.concatenate([fine.ravel(), knots[-1:]]))
    mid = ((fine[:-1] + fine[1:]) * 0.5 - t_ref) / NS_PER_S
    values = spline(mid)
    return fine, values[:, :3], values[:, 3:]


def preintegrate(
    imu: ImuData,
    t0_ns: int,
    t1_ns: int,
    bias_gyro: np.ndarray,
    bias_accel: np.ndarray,
    params: gtsam.PreintegrationParams,
    substeps: int = SUBSTEPS,
) -> gtsam.PreintegratedImuMeasurements | gtsam.PreintegratedCombinedMeasurements:
    """gtsam preintegration from t0 to t1 with the biases as linearization point
    (``PreintegratedCombinedMeasurements`` when params are combined ones: the tracker's)."""
    bias = gtsam.imuBias.ConstantBias(np.asarray(bias_accel, float), np.asarray(bias_gyro, float))
    if isinstance(params, gtsam.PreintegrationCombinedParams):
        pim = gtsam.PreintegratedCombinedMeasurements(params, bias)
    else:
        pim = gtsam.PreintegratedImuMeasurements(params, bias)
    knots, gyro, accel = _pieces(imu, t0_ns, t1_ns, substeps)
    dts = np.diff(knots) / NS_PER_S
    # gtsam rotates each piece's acceleration with the orientation at the piece's start.
    # Rotating the (bias-corrected) acceleration by half the piece's rotation beforehand
    # makes that the orientation at the piece's middle: a midpoint rule, exact to O(dt^2).
    bg, ba = np.asarray(bias_gyro, float), np.asarray(bias_accel, float)
    half = Rotation.from_rotvec(0.5 * (gyro - bg) * dts[:, None])
    accel_mid = half.apply(accel - ba) + ba
    for k in range(dts.shape[0]):
        if dts[k] > 0:
            pim.integrateMeasurement(accel_mid[k], gyro[k], float(dts[k]))
    return pim


def preintegrate_window(
    imu: ImuData,
    t_ns: np.ndarray,
    bias_gyro: np.ndarray | None = None,
    bias_accel: np.ndarray | None = None,
    noise: ImuNoise | None = None,
    gravity: float = GRAVITY,
) -> Preintegration:
    """Preintegrate from keyframe 0 to every keyframe (t_ns [N], increasing).

    Returns the cumulative deltas (for the linear system) and one gtsam preintegration per
    consecutive keyframe pair (for the refinement's IMU factors).
    """
    t_ns = np.asarray(t_ns, dtype=np.int64)
    bg = np.zeros(3) if bias_gyro is None else np.asarray(bias_gyro, float)
    ba = np.zeros(3) if bias_accel is None else np.asarray(bias_accel, float)
    params = imu_params(noise or ImuNoise(1e-4, 1e-5, 1e-3, 1e-4), gravity)
    n = t_ns.shape[0]
    R = np.tile(np.eye(3), (n, 1, 1))
    alpha = np.zeros((n, 3))
    beta = np.zeros((n, 3))
    segments = []
    for i in range(1, n):
        seg = preintegrate(imu, int(t_ns[i - 1]), int(t_ns[i]), bg, ba, params)
        segments.append(seg)
        dt = seg.deltaTij()
        dR = seg.deltaRij().matrix()
        dp, dv = np.asarray(seg.deltaPij()), np.asarray(seg.deltaVij())
        # Compose the segment (i-1 -> i) onto the cumulative deltas (0 -> i-1).
        alpha[i] = alpha[i - 1] + beta[i - 1] * dt + R[i - 1] @ dp
        beta[i] = beta[i - 1] + R[i - 1] @ dv
        R[i] = R[i - 1] @ dR
    dt_s = (t_ns - t_ns[0]) / NS_PER_S
    return Preintegration(dt_s, R, alpha, beta, bg, ba, segments)


def window_signal(
    imu: ImuData, t0_ns: int, t1_ns: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(piece boundaries t_ns [K+1], gyro [K,3], accel [K,3]) over [t0, t1]: the IMU sample
    intervals with the mean of their two ends, the pieces ``rotation_angle_deg`` integrates
    (the excitation evidence of a window)."""
    return _pieces(imu, t0_ns, t1_ns)


def rotation_angle_deg(
    imu: ImuData, t0_ns: int, t1_ns: int, bias_gyro: np.ndarray | None = None
) -> float:
    """Integrated gyro rotation over [t0, t1]: ∫ |w_m - b_g| dt, in degrees.

    The path length of the rotation, not the angle of the net rotation: a window that turns
    left and back again has excited the IMU as much as one that keeps turning.
    """
    bg = np.zeros(3) if bias_gyro is None else np.asarray(bias_gyro, float)
    knots, gyro, _ = _pieces(imu, t0_ns, t1_ns)
    dts = np.diff(knots) / NS_PER_S
    return float(np.degrees(np.sum(np.linalg.norm(gyro - bg, axis=1) * dts)))


def max_gap_s(imu: ImuData, t0_ns: int, t1_ns: int) -> float:
    """Largest time between consecutive IMU samples covering [t0, t1] (inf if uncovered)."""
    if len(imu) < 2 or t0_ns < imu.t_ns[0] or t1_ns > imu.t_ns[-1]:
        return float("inf")
    i0 = max(int(np.searchsorted(imu.t_ns, t0_ns, side="right")) - 1, 0)
    i1 = min(int(np.searchsorted(imu.t_ns, t1_ns, side="left")), len(imu) - 1)
    if i1 <= i0:
        return 0.0
    return float(np.max(np.diff(imu.t_ns[i0 : i1 + 1])) / NS_PER_S)
