"""The emulated map's pose errors: per frame (pose_rot_deg, pose_trans_rel, blur) and the
window's smooth trajectory drift (drift_*).

The drift is the error of an odometry whose every step errs the same way in the camera's own
frame: one draw per window of a rotation rate omega and an acceleration a (camera frame) and
a velocity u (frame C0). Frame i, tau_i seconds after frame 0, is turned by exp(omega tau_i)
in its own frame and moved by u tau_i + the double integral of R_C0_C(t) a. To an IMU this is
a constant gyroscope bias, a velocity offset and a constant accelerometer bias, so it costs
the zero-bias linear stage what a bias would (and, as a bias, separates from gravity as the
camera turns), while a refinement that estimates the biases follows it without a
reprojection residual. The profile gives the drift's size at the window's last keyframe (the
model errs per prediction, whatever time its frames span): with T the span, omega =
drift_rot_deg / T, u = drift_lin_rel x mean depth / T, a = 2 drift_quad_rel x mean depth / T^2
(each axis N(0, std^2)).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial.transform import Rotation

#: step of the drift's double integral (s)
DRIFT_DT_S = 0.0025


def has_drift(prof) -> bool:
    return prof.drift_rot_deg > 0 or prof.drift_lin_rel > 0 or prof.drift_quad_rel > 0


def trajectory_drift(
    prof,
    rng: np.random.Generator,
    t_ns: np.ndarray,
    mean_depth: float,
    rotations: Callable[[np.ndarray], np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame rotation in the camera's frame [N,3,3] and translation in C0 [N,3] (m) of
    the drift; frame 0 exact. rotations(t_ns) gives R_C0_C [M,3,3] of the true camera at
    those times (the first one is frame 0's)."""
    t_ns = np.asarray(t_ns, np.int64)
    tau = (t_ns - t_ns[0]).astype(np.float64) * 1e-9
    span = max(float(tau[-1]), 1e-3)
    omega = np.radians(prof.drift_rot_deg) / span * rng.standard_normal(3)
    u = prof.drift_lin_rel * mean_depth / span * rng.standard_normal(3)
    a = 2.0 * prof.drift_quad_rel * mean_depth / span**2 * rng.standard_normal(3)
    dR = Rotation.from_rotvec(tau[:, None] * omega).as_matrix()
    dp = tau[:, None] * u
    if prof.drift_quad_rel > 0 and tau[-1] > 0:
        n = max(2, int(np.ceil(tau[-1] / DRIFT_DT_S)) + 1)
        grid = np.linspace(0.0, tau[-1], n)
        acc = rotations(t_ns[0] + np.rint(grid * 1e9).astype(np.int64)) @ a  # [n,3] in C0
        h = grid[1] - grid[0]
        vel = np.vstack([np.zeros(3), np.cumsum(0.5 * h * (acc[1:] + acc[:-1]), axis=0)])
        pos = np.vstack([np.zeros(3), np.cumsum(0.5 * h * (vel[1:] + vel[:-1]), axis=0)])
        dp = dp + np.stack([np.interp(tau, grid, pos[:, k]) for k in range(3)], axis=1)
    return dR, dp


def perturb_poses(prof, rng, t_ns, R_C0_Ci, p_C0_Ci, sigmas, mean_depth: float, rotations):
    """The map's poses of the keyframes with the per-frame errors (std ``sigmas`` = ([N,1]
    rad, [N,1] m) or None) and then the drift applied, drawn from rng in that order."""
    N = R_C0_Ci.shape[0]
    if sigmas is not None:
        sig_rot, sig_p = sigmas
        dR = Rotation.from_rotvec(sig_rot * rng.standard_normal((N, 3))).as_matrix()
        dp = sig_p * rng.standard_normal((N, 3))
        dR[0], dp[0] = np.eye(3), 0.0  # C0 is the map's own frame
        R_C0_Ci, p_C0_Ci = dR @ R_C0_Ci, p_C0_Ci + dp
    if has_drift(prof):
        dR, dp = trajectory_drift(prof, rng, t_ns, mean_depth, rotations)
        R_C0_Ci, p_C0_Ci = R_C0_Ci @ dR, p_C0_Ci + dp
    return R_C0_Ci, p_C0_Ci
