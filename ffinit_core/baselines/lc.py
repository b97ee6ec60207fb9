"""LC: the model's up-to-scale camera poses aligned with the preintegrated IMU, after
VINS-Mono's visual-inertial alignment (Qin et al. 2018, ``initial_aligment.cpp``; the
equations are written here in the project's frames, docs/baselines.md).

Inputs: the keyframes' predicted camera poses R_C0_Ck, p̄_C0_Ck (metric p = s p̄), the
preintegration between consecutive keyframes (Δt_k, α_k, β_k, ΔR_k, each in body frame k) and
T_I_C. Body orientations from vision: R_C0_Ik = R_C0_Ck R_C_I.

1. **Gyroscope bias** (``gyro_bias``): Gauss-Newton on Σ_k |Log(ΔR_k(b_g)ᵀ R_Ik_C0 R_C0_Ik+1)|²,
   ΔR_k(b_g) by the preintegration's first-order bias correction; after each step the
   keyframes are preintegrated again at the new bias (VINS repropagates too).
2. **Linear alignment** (``align``), unknowns x = [v_0 .. v_N-1 (each in its own body frame),
   g_C0, s], per keyframe pair:

       -Δt v_k + ½ Δt² R_Ik_C0 g + R_Ik_C0 (p̄_Ck+1 - p̄_Ck) s = α_k + R_Ik_Ik+1 p_I_C - p_I_C
       -v_k + R_Ik_Ik+1 v_k+1 + Δt R_Ik_C0 g = β_k

   (g = R_C0_G g_G, the "up" vector of DESIGN §3). Least squares on column-scaled A
   (unweighted, as VINS). Refused when A loses rank, when | |g| - 9.81 | exceeds
   ``lc_gravity_tol`` (VINS: 1) or when s <= 0 (VINS's checks).
3. **Gravity refinement** on the tangent space: g = 9.81 (ĝ0 + B w) / |..| with B two unit
   vectors orthogonal to ĝ0, the rows above re-solved for [v, w, s], REFINE_ITERATIONS times.

Output in the project's frames: g_I0 = R_I_C g_C0, v_I0 = v_0, the metric scale s, and the
aligned trajectory in G (origin at I0) that starts the feature VI-BA.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from ffinit_core.baselines.records import AlignedTrajectory
from ffinit_core.imu import preintegrate_window
from ffinit_core.init import checks
from ffinit_core.init.linear import gravity_aligned_rotation
from ffinit_core.init.records import Failure, LinearSolution, Preintegration
from ffinit_core.options import InitConfig
from ffinit_core.types import Calibration, ImuData

#: Tangent-space refinements of gravity (VINS-Mono: 4).
REFINE_ITERATIONS = 4
#: Gauss-Newton steps of the gyroscope bias, each followed by a new preintegration.
BIAS_ITERATIONS = 2
#: Step of the numerical bias Jacobian (rad/s): the correction is linear in it.
BIAS_EPS = 1e-4


@dataclass
class Alignment:
    """The aligned solution: g_C0, g_I0 [3], v_k [N,3] (body frames), s, the singular values
    of the column-scaled free alignment, its |g| and the RMS row residual of the final solve."""

    g_C0: np.ndarray
    g_I0: np.ndarray
    v_k: np.ndarray
    scale: float
    singular_values: np.ndarray
    g_norm_free: float
    residual: float


def _log(R: np.ndarray) -> np.ndarray:
    return np.asarray(gtsam.Rot3.Logmap(gtsam.Rot3(R)))


def _rotation_residuals(segments, R_vis, b_a, b_g) -> np.ndarray:
    """[3(N-1)]: Log(ΔR_k(b_g)ᵀ R_vis_k) with the first-order bias correction of each segment."""
    bias = gtsam.imuBias.ConstantBias(np.asarray(b_a, float), np.asarray(b_g, float))
    out = []
    for seg, Rv in zip(segments, R_vis, strict=True):
        dR = seg.predict(gtsam.NavState(), bias).attitude().matrix()
        out.append(_log(dR.T @ Rv))
    return np.concatenate(out)


def gyro_bias(
    R_C0_Ck: np.ndarray,
    preint: Preintegration,
    imu: ImuData,
    t_ns: np.ndarray,
    calib: Calibration,
    gravity: float,
) -> tuple[np.ndarray, Preintegration, float]:
    """Step 1: (b_g [3], the keyframes preintegrated at it, RMS rotation residual in rad).

    The accelerometer bias stays at the preintegration's linearization point.
    """
    R_C0_I = R_C0_Ck @ calib.R_I_C.T
    R_vis = [R_C0_I[k].T @ R_C0_I[k + 1] for k in range(R_C0_I.shape[0] - 1)]
    b_a = np.asarray(preint.bias_accel, float)
    b_g = np.asarray(preint.bias_gyro, float).copy()
    pre = preint
    for _ in range(BIAS_ITERATIONS):
        r = _rotation_residuals(pre.segments, R_vis, b_a, b_g)
        J = np.empty((r.size, 3))
        for a in range(3):
            step = np.zeros(3)
            step[a] = BIAS_EPS
            J[:, a] = (_rotation_residuals(pre.segments, R_vis, b_a, b_g + step) - r) / BIAS_EPS
        b_g = b_g - np.linalg.solve(J.T @ J, J.T @ r)
        pre = preintegrate_window(imu, t_ns, b_g, b_a, calib.imu_noise, gravity)
    r = _rotation_residuals(pre.segments, R_vis, b_a, b_g)
    return b_g, pre, float(np.sqrt(np.mean(r**2)))


def tangent_basis(g0: np.ndarray) -> np.ndarray:
    """[3,2]: two orthonormal vectors orthogonal to g0 (VINS-Mono's TangentBasis)."""
    a = g0 / np.linalg.norm(g0)
    e = np.array([0.0, 0.0, 1.0])
    if abs(a @ e) > 1.0 - 1e-9:
        e = np.array([1.0, 0.0, 0.0])
    b = e - a * (a @ e)
    b /= np.linalg.norm(b)
    return np.stack([b, np.cross(a, b)], axis=1)


def alignment_rows(R_C0_I, p_bar, preint, p_I_C, g0=None, B=None):
    """Rows of step 2 (g free: columns [v_0..v_N-1, g, s]) or step 3 (g = g0 + B w: columns
    [v_0..v_N-1, w, s]). Returns A [6(N-1), n], b [6(N-1)]."""
    N = R_C0_I.shape[0]
    ng = 3 if B is None else 2
    n = 3 * N + ng + 1
    A = np.zeros((6 * (N - 1), n))
    b = np.zeros(6 * (N - 1))
    for k, seg in enumerate(preint.segments[: N - 1]):
        dt = seg.deltaTij()
        R_k_C0 = R_C0_I[k].T
        R_k_k1 = R_k_C0 @ R_C0_I[k + 1]
        rp, rv = slice(6 * k, 6 * k + 3), slice(6 * k + 3, 6 * k + 6)
        Gp, Gv = 0.5 * dt**2 * R_k_C0, dt * R_k_C0
        A[rp, 3 * k : 3 * k + 3] = -dt * np.eye(3)
        A[rp, -1] = R_k_C0 @ (p_bar[k + 1] - p_bar[k])
        b[rp] = np.asarray(seg.deltaPij()) + R_k_k1 @ p_I_C - p_I_C
        A[rv, 3 * k : 3 * k + 3] = -np.eye(3)
        A[rv, 3 * k + 3 : 3 * k + 6] = R_k_k1
        b[rv] = np.asarray(seg.deltaVij())
        if B is None:
            A[rp, 3 * N : 3 * N + 3], A[rv, 3 * N : 3 * N + 3] = Gp, Gv
        else:
            A[rp, 3 * N : 3 * N + 2], A[rv, 3 * N : 3 * N + 2] = Gp @ B, Gv @ B
            b[rp] -= Gp @ g0
            b[rv] -= Gv @ g0
    return A, b


def _lstsq(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least squares on unit-norm columns (metres, seconds and the scale differ by orders of
    magnitude); returns (x, singular values of the column-scaled A)."""
    scale = np.linalg.norm(A, axis=0)
    scale[scale == 0] = 1.0
    sv = np.linalg.svd(A / scale, compute_uv=False)
    x = np.linalg.lstsq(A / scale, b, rcond=None)[0] / scale
    return x, sv


def align(
    R_C0_Ck: np.ndarray,
    p_C0_Ck: np.ndarray,
    preint: Preintegration,
    calib: Calibration,
    config: InitConfig,
) -> Alignment | Failure:
    """Steps 2 and 3 (module doc) on the keyframe preintegration (at the gyroscope bias)."""
    R_C0_I = R_C0_Ck @ calib.R_I_C.T
    N = R_C0_I.shape[0]
    A, b = alignment_rows(R_C0_I, p_C0_Ck, preint, calib.p_I_C)
    fail = checks.gate(
        "lin.rank_deficient", A.shape[0], A.shape[1],
        f"{A.shape[0]} alignment rows < {A.shape[1]} unknowns ({N} keyframes)", note="rows",
        option=None,
    )  # fmt: skip
    if fail is not None:
        return fail
    x, sv = _lstsq(A, b)
    rank = int(np.sum(sv > config.linear.rank_rtol * sv[0]))
    fail = checks.gate(
        "lin.rank_deficient", rank, A.shape[1],
        f"alignment rank {rank} < {A.shape[1]} unknowns", note="alignment",
    )  # fmt: skip
    if fail is not None:
        return fail
    g, s = x[3 * N : 3 * N + 3], float(x[-1])
    g_norm = float(np.linalg.norm(g))
    tol = config.baselines.lc_gravity_tol
    fail = checks.gate(
        "lin.alignment", abs(g_norm - config.gravity), tol,
        f"| |g| - {config.gravity:g} | = {abs(g_norm - config.gravity):.3g} m/s^2 of the "
        f"free alignment > {tol:g} (VINS-Mono's check)",
    )  # fmt: skip
    if fail is not None:
        return fail
    fail = checks.gate("lin.negative_scale", s, 0.0, f"alignment scale {s:.3g} <= 0")
    if fail is not None:
        return fail
    g0 = g / g_norm * config.gravity
    for _ in range(REFINE_ITERATIONS):
        B = tangent_basis(g0)
        A2, b2 = alignment_rows(R_C0_I, p_C0_Ck, preint, calib.p_I_C, g0, B)
        x, _ = _lstsq(A2, b2)
        g0 = g0 + B @ x[3 * N : 3 * N + 2]
        g0 = g0 / np.linalg.norm(g0) * config.gravity
    s = float(x[-1])
    fail = checks.gate(
        "lin.negative_scale", s, 0.0, f"refined alignment scale {s:.3g} <= 0",
        note="gravity refined",
    )  # fmt: skip
    if fail is not None:
        return fail
    residual = float(np.sqrt(np.mean((A2 @ x - b2) ** 2)))
    return Alignment(g0, calib.R_I_C @ g0, x[: 3 * N].reshape(N, 3), s, sv, g_norm, residual)


def aligned_states(
    al: Alignment,
    R_C0_Ck: np.ndarray,
    p_C0_Ck: np.ndarray,
    calib: Calibration,
    b_g: np.ndarray,
    rotation_residual_rad: float,
) -> tuple[LinearSolution, AlignedTrajectory]:
    """The keyframe states in G (gravity-aligned, yaw of I0, origin at I0) from the alignment:
    the linear solution LC reports and the aligned camera trajectory (with the bias step's
    b_g and rotation residual)."""
    R_G_I0 = gravity_aligned_rotation(al.g_I0)
    R_G_C0 = R_G_I0 @ calib.R_I_C
    R_G_Ck = R_G_C0[None] @ R_C0_Ck
    p_G_Ck = (al.scale * p_C0_Ck) @ R_G_C0.T + R_G_I0 @ calib.p_I_C
    R_G_Ik = R_G_Ck @ calib.R_I_C.T
    p_G_Ik = p_G_Ck - np.einsum("kij,j->ki", R_G_Ik, calib.p_I_C)
    v_G_Ik = np.einsum("kij,kj->ki", R_G_Ik, al.v_k)
    linear = LinearSolution(al.scale, al.v_k[0], al.g_I0, R_G_I0, R_G_Ik, p_G_Ik, v_G_Ik,
                            al.residual)  # fmt: skip
    trajectory = AlignedTrajectory(R_G_Ck, p_G_Ck, v_G_Ik, al.scale, np.asarray(b_g, float),
                                   float(rotation_residual_rad), al.g_norm_free)  # fmt: skip
    return linear, trajectory
