"""Plain data in and out of the tracker (no gtsam objects).

Frames and conventions as DESIGN.md §3: G gravity-aligned (z up, g_G = [0, 0, +9.81]; the
accelerometer reads a_m = R_I_G (a_G + g_G) + b_a), I the IMU, C the camera; R_a_b maps b
into a; times int64 ns. The tracker works in the initializer's G (yaw of I0, origin at I0).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ffinit_core.init.records import Failure
from ffinit_core.types import ImuData, ImuNoise


@dataclass
class TrackStart:
    """An initializer's output: where the tracker starts.

    t_ns [N] keyframe times (the tracker starts at t_ns[-1]); R_G_I [N,3,3], p_G_I [N,3],
    v_G_I [N,3] keyframe states in G at the estimated metric scale; b_g, b_a [3] biases of
    the newest keyframe; cov [15,15] covariance of the newest state ordered orientation,
    position (both in the body frame: gtsam's Pose3 tangent, T Exp(xi)), velocity, b_g, b_a:
    ``CovarianceResult.matrix``'s order.
    """

    t_ns: np.ndarray
    R_G_I: np.ndarray
    p_G_I: np.ndarray
    v_G_I: np.ndarray
    b_g: np.ndarray
    b_a: np.ndarray
    cov: np.ndarray


@dataclass
class SensorData:
    """What the tracker reads.

    frame_t_ns [F] camera times; image(i) -> uint8 [H,W] of frame i on the ideal pinhole
    ``camera`` (the model grid: ``K``, ``intrinsics``, ``unproject``); images(indices) the
    same for several frames (decoded in parallel); T_I_C [4,4] camera-to-IMU; imu the IMU
    samples and noise its densities (Kalibr convention).
    """

    frame_t_ns: np.ndarray
    images: Callable[[list[int]], list[np.ndarray]]
    camera: object
    T_I_C: np.ndarray
    imu: ImuData
    noise: ImuNoise
    gravity: float = 9.81
    #: the VIO's feature runs kept for other trackers starting at the same frame
    #: (vio.FrameFeatures; a few, least recently used dropped)
    feature_runs: dict = field(default_factory=dict, repr=False, compare=False)

    def image(self, i: int) -> np.ndarray:
        return self.images([int(i)])[0]


@dataclass
class TrackResult:
    """The tracker's output, one row per processed camera frame k (from the start on).

    t_ns [K]; p_G_I [K,3], q_G_I [K,4] (x,y,z,w), v_G_I [K,3], b_g, b_a [K,3]: the online
    estimate (the newest state right after frame k: what one would fly on; IMU-propagated
    from the last keyframe for the others); is_keyframe [K]; num_tracks [K] KLT tracks
    alive; num_obs [K] landmark observations added at a keyframe (0 else); num_rejected [K]
    observations of landmarks the χ² gate refused there; num_landmarks [K] in the window;
    timing_ms {klt, factors, update, propagate} [K] wall clock each, with ``_cpu``
    twins (process CPU time). failure: track.diverged / track.lost (category ``track``), the
    loop stops there (failed_at: its row); track.ate needs the truth (``evaluate``).
    """

    t_ns: np.ndarray
    p_G_I: np.ndarray
    q_G_I: np.ndarray
    v_G_I: np.ndarray
    b_g: np.ndarray
    b_a: np.ndarray
    is_keyframe: np.ndarray
    num_tracks: np.ndarray
    num_obs: np.ndarray
    num_landmarks: np.ndarray
    num_rejected: np.ndarray | None = None
    timing_ms: dict = field(default_factory=dict)
    failure: Failure | None = None
    failed_at: int | None = None
    #: times gtsam's Cholesky threw on a positive definite system and the smoother went on
    #: with QR (``solver.FixedLagSolver``)
    solver_fallbacks: int = 0

    @property
    def tracked(self) -> np.ndarray:
        """[K] bool: rows with an estimate (the loop stops at a failure)."""
        return np.isfinite(self.p_G_I[:, 0])

    @property
    def duration_s(self) -> float:
        """Time from the start to the last row with an estimate."""
        ok = np.flatnonzero(self.tracked)
        return 0.0 if ok.size == 0 else float(self.t_ns[ok[-1]] - self.t_ns[0]) / 1e9


@dataclass
class TrackOutcome:
    """One initialization tracked and scored (evaluate.track_initialization).

    The trajectory the paper's Traj. ATE is computed on: the init window's keyframes before
    the newest one, then every tracked frame (``n_window`` rows of the window first):
    t_ns [M], p_est [M,3] / R_est [M,3,3] in the tracker's G, p_true / R_true the ground
    truth (the dataset's world frame); R_align [3,3], t_align [3] the 4-DoF alignment of the
    whole trajectory onto the truth, error_m [M] the per-row position error after it.
    win_* over the window's keyframes alone (their own alignment), traj_* over everything:
    position RMSE (m) and orientation RMSE (deg), no scale correction. failure: the tracker's
    own (diverged / lost) or track.ate; tracked: no failure (the paper's criterion iii).
    """

    start: TrackStart
    result: TrackResult | None
    t_ns: np.ndarray
    n_window: int
    p_est: np.ndarray
    R_est: np.ndarray
    p_true: np.ndarray
    R_true: np.ndarray
    R_align: np.ndarray
    t_align: np.ndarray
    error_m: np.ndarray
    win_ate_m: float
    win_ate_deg: float
    traj_ate_m: float | None
    traj_ate_deg: float | None
    failure: Failure | None
    ms: float = 0.0

    @property
    def tracked(self) -> bool:
        return self.result is not None and self.failure is None
