"""The plain data passed between the initializer's stages and reported to observers.

Data flows one way: Window -> Preintegration -> Prediction -> Samples -> LinearSystem ->
RansacResult -> LinearSolution -> Regions -> RefinedSolution -> CovarianceResult ->
InitResult. Each stage is a function of plain data returning one of these records (or a
Failure). Observers receive ``(stage_name, record)`` for each stage, in that order; the stage
names are the constants in ``STAGES``.

Frames: I0/C0 are the oldest keyframe of the window; G is gravity aligned with the yaw of I0
(R_G_I0 from Gram-Schmidt on g_I0), origin at I0.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ffinit_core.types import Preintegration  # noqa: F401 - a stage record, defined with the IMU types

STAGES = (
    "window",  # Window
    "preintegration",  # Preintegration
    "prediction",  # models.base.Prediction (methods that use the model)
    "tracks",  # features.klt.Tracks (methods that use feature tracks)
    "frame_tracks",  # features.tracker.FrameTracks (every frame of the window: the baselines)
    "pose_selection",  # baselines.records.PoseSelection (dongsi: its pose times, features)
    "depth_priors",  # baselines.records.DepthPriors (dep_ab, dep_const: depth at the tracks)
    "samples",  # Samples
    "linear_system",  # LinearSystem
    "ransac",  # RansacResult
    "aligned_trajectory",  # baselines.records.AlignedTrajectory (lc: poses aligned with IMU)
    "linear_solution",  # LinearSolution
    "depth_affine",  # baselines.records.DepthAffine (dep_ab: the closed form's affines)
    "regions",  # Regions
    "depth_affine_refined",  # baselines.records.DepthAffine (dep_ab, dep_const: refined)
    "refined",  # RefinedSolution
    "covariance",  # CovarianceResult
    "result",  # InitResult (always last, also on failure)
)

CATEGORIES = ("obs", "lin", "nl", "cov", "error", "cancelled")
#: What each category means, one line each (the app's legend; DESIGN §5).
CATEGORY_DOC = {
    "obs": "observability: the window's data cannot determine the state (too little rotation, "
    "too few frames, samples or tracks, an IMU gap)",
    "lin": "linear stage: the closed-form system is rank deficient or ill-conditioned, RANSAC "
    "finds too few inliers, or its solution does not fit",
    "nl": "refinement: the VI-BA did not converge, its reprojection residual is too large or "
    "its regional scales disagree",
    "cov": "covariance: the newest state's marginal covariance is singular or not positive "
    "definite",
    "error": "an exception inside a stage (a bug or bad data), not a refusal by a check",
    "cancelled": "the attempt was stopped by the user (or replaced) before it finished",
}
#: Check statuses: evaluated and passed / failed, never evaluated because an earlier check or
#: stage ended the attempt, or not evaluated on a successful attempt (e.g. RANSAC off).
CHECK_STATUSES = ("pass", "fail", "not reached", "skipped")


class Observer(Protocol):
    """Anything with ``on_stage``; the pipeline never depends on what it does."""

    def on_stage(self, stage: str, record: Any) -> None: ...


@dataclass(frozen=True)
class Failure:
    """Why an attempt was refused: category obs|lin|nl|cov|error, reason e.g.
    ``obs.low_rotation``, the measured value against its threshold, and a sentence."""

    category: str
    reason: str
    message: str
    measured: float | None = None
    threshold: float | None = None

    def to_dict(self) -> dict:
        return {
            "category": self.category,
            "reason": self.reason,
            "message": self.message,
            "measured": self.measured,
            "threshold": self.threshold,
        }


@dataclass(frozen=True)
class Check:
    """One acceptance check of an attempt: ``name`` is the failure reason it guards (e.g.
    ``obs.low_rotation``), measured against threshold with ``direction`` the passing relation
    (measured >= threshold, ...), ``option`` the option-table name holding the threshold (None
    when the threshold is fixed), ``status`` one of CHECK_STATUSES, ``note`` what was
    measured when a check runs twice (e.g. "RANSAC inliers")."""

    name: str
    status: str
    measured: float | None = None
    threshold: float | None = None
    direction: str = ""
    option: str | None = None
    unit: str = ""
    note: str = ""

    @property
    def category(self) -> str:
        return self.name.split(".", 1)[0]

    @property
    def margin(self) -> float | None:
        """measured - threshold (None when either is missing); its sign says which side."""
        if self.measured is None or self.threshold is None:
            return None
        return float(self.measured) - float(self.threshold)

    @property
    def slack(self) -> float | None:
        """Distance to the threshold on the passing side, relative to |threshold| (negative:
        failed; 0.05: passed by 5 %); None without numbers. A threshold of 0 gives +-inf."""
        m = self.margin
        if m is None or self.direction not in (">=", ">", "<=", "<"):
            return None
        signed = m if self.direction.startswith(">") else -m
        scale = abs(float(self.threshold))
        if scale == 0.0:
            return float("inf") if signed > 0 else (float("-inf") if signed < 0 else 0.0)
        return signed / scale

    def to_dict(self) -> dict:
        def num(v: float | None) -> float | None:
            return None if v is None or not np.isfinite(v) else float(v)

        return {
            "name": self.name,
            "category": self.category,
            "status": self.status,
            "passed": self.status == "pass",
            "measured": num(self.measured),
            "threshold": num(self.threshold),
            "margin": num(self.margin),
            "direction": self.direction,
            "option": self.option,
            "unit": self.unit,
            "note": self.note,
        }


@dataclass
class Excitation:
    """The window's IMU signal: the evidence of the obs checks, also for a refused window.

    t_start_ns / t_new_ns: the window; t_ns [K+1] piece boundaries (IMU sample times and the
    window ends); gyro_norm [K] |w_m| rad/s and accel_norm [K] |a_m| m/s^2 of each piece;
    rotation_deg [K+1]: the integrated rotation from t_start (its last value is the gate's
    ``Window.rotation_deg``); accel_std: std of |a_m| over the window (m/s^2: how much the
    specific force varies, i.e. the accelerometer excitation); frame_t_ns: the camera
    frames of the window; keyframe_t_ns: the keyframes (empty when refused before).
    """

    t_start_ns: int
    t_new_ns: int
    t_ns: np.ndarray
    gyro_norm: np.ndarray
    accel_norm: np.ndarray
    rotation_deg: np.ndarray
    accel_std: float
    frame_t_ns: np.ndarray
    keyframe_t_ns: np.ndarray


@dataclass
class Window:
    """The attempt's window [t_start, t_new] and its N keyframes (always first and last).

    frame_index [N]: indices into sequence.frames; t_ns [N] int64 keyframe times;
    images [N,H,W] uint8 on the model grid (None until loaded); load: () -> images or the
    Failure refusing them, called by the first ``keyframe_images()`` (decoding and remapping
    costs more than the rest of the window stage, and only a model that reads images, KLT
    or the display need them); rotation_deg: integrated gyro rotation over the window (the
    excitation gate).
    """

    t_new_ns: int
    t_start_ns: int
    frame_index: np.ndarray
    t_ns: np.ndarray
    rotation_deg: float
    images: np.ndarray | None = None
    max_imu_gap_s: float | None = None  # largest IMU gap inside the window (the gap gate)
    n_frames: int | None = None  # camera frames in the window (the frame-count gate)
    load: Any = field(default=None, repr=False, compare=False)
    #: what the methods of one window derive alike from its frames, computed by the first
    #: and reused by the others (a WindowMemo shares the window): tracker options ->
    #: (FrameTracks, ms it took); AttemptContext.frame_tracks
    shared_tracks: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def keyframe_images(self) -> np.ndarray | Failure | None:
        """The keyframe images, loaded on the first call (then kept); the loader's Failure
        (obs.missing_image) if they cannot be read; None for a window without images."""
        if self.images is None and self.load is not None:
            images = self.load()
            if isinstance(images, Failure):
                return images
            self.images, self.load = images, None
        return self.images


@dataclass
class Samples:
    """Sampled cells of the point map (frame 0 excluded).

    frame [M] keyframe index (1..N-1); pixel [M,2] model-grid pixel (u right, v down);
    uv [M,2] normalized coordinates (x/z, y/z); points_C0 [M,3] predicted points (up to
    scale); conf [M] confidence.
    """

    frame: np.ndarray
    pixel: np.ndarray
    uv: np.ndarray
    points_C0: np.ndarray
    conf: np.ndarray

    def __len__(self) -> int:
        return int(self.frame.shape[0])

    def subset(self, mask: np.ndarray) -> Samples:
        return Samples(
            self.frame[mask], self.pixel[mask], self.uv[mask], self.points_C0[mask], self.conf[mask]
        )


@dataclass
class LinearSystem:
    """Stacked rows A x = b, x = [s, v_I0, g_I0]; row k of sample m is 2m+k.

    weights [2M]: sqrt(conf) per row (A, b are unweighted here).
    singular_values [7] of the weighted A; sv_block [4] of its [s, v] columns;
    cond / cond_block: their condition numbers; rank: numerical rank of the weighted A.
    """

    A: np.ndarray
    b: np.ndarray
    weights: np.ndarray
    singular_values: np.ndarray
    sv_block: np.ndarray
    cond: float
    cond_block: float
    rank: int
    # Added by the linear stage (optional, additive): depth of each sample in the camera that
    # sees it, z = depth_A @ x - depth_b [M] (third row of the projection), for RANSAC's
    # cheirality test.
    depth_A: np.ndarray | None = None
    depth_b: np.ndarray | None = None


@dataclass
class RansacResult:
    """inlier_mask [M] over samples (after the local refits); inlier_ratio of that mask;
    iterations actually run; best_score of the winning hypothesis before the local refits:
    its inlier ratio (ransac_select = inliers) or its refit RMS residual (residual).
    x [7]: the constrained solve on inlier_mask when the last local refit was on that mask
    (the final solve then needs no second one), else None."""

    inlier_mask: np.ndarray
    inlier_ratio: float
    iterations: int
    best_score: float
    x: np.ndarray | None = None


@dataclass
class LinearSolution:
    """Linear-stage estimate: scale s (metric = s * predicted), v_I0, g_I0 (|g| = 9.81).

    R_G_I0 [3,3] from g_I0 by Gram-Schmidt (yaw free). Keyframe states in G (origin at I0):
    R_G_Ii [N,3,3], p_G_Ii [N,3], v_G_Ii [N,3], propagated with the preintegration.
    mean_residual: mean |weighted row residual| over the rows of the solve (both rows of
    every RANSAC inlier; of every sample without RANSAC). Dong-Si: mean 2-row residual
    norm of its track observations.
    metric: the solution is metric by construction and estimates no scale (Dong-Si's
    closed form, scale 1): no scale error is scored.
    """

    scale: float
    v_I0: np.ndarray
    g_I0: np.ndarray
    R_G_I0: np.ndarray
    R_G_Ii: np.ndarray
    p_G_Ii: np.ndarray
    v_G_Ii: np.ndarray
    mean_residual: float
    metric: bool = False


@dataclass
class Regions:
    """Regional scale grid on the principal plane of the inlier points (C0).

    n: grid side (n*n regions); center [3], axes [2,3] (two largest PCA axes);
    bounds [2,2] = [[min_a, max_a], [min_b, max_b]] (already widened by 1 %);
    index [M] region of each (inlier) sample, row-major (a slow, b fast... see regions.py).
    """

    n: int
    center: np.ndarray
    axes: np.ndarray
    bounds: np.ndarray
    index: np.ndarray


@dataclass
class RefinedSolution:
    """Refined keyframe states and scales (FF, SC or Dong-Si VI-BA).

    scales [n*n] (one for dongsi: 1.0 metric); keyframe states in G (origin at I0):
    R_G_Ii [N,3,3], p_G_Ii [N,3], v_G_Ii [N,3]; b_g, b_a [3] (newest keyframe);
    v_I0, g_I0 [3] expressed in I0 for comparison with the linear stage.
    graph / values: the solver's problem (opaque) for the covariance stage; information:
    optionally the solver's dense information at values (init/ff_problem.DenseInformation).
    metric: the VI-BA has metric landmarks and no scale variable (dongsi, lc): no scale
    error is scored.
    """

    method: str
    scales: np.ndarray
    R_G_Ii: np.ndarray
    p_G_Ii: np.ndarray
    v_G_Ii: np.ndarray
    b_g: np.ndarray
    b_a: np.ndarray
    v_I0: np.ndarray
    g_I0: np.ndarray
    iterations: int
    converged: bool
    mean_residual_px: float
    graph: Any = None
    values: Any = None
    information: Any = None
    # Evidence of the nl checks (optional): mean reprojection residual (px) of each keyframe
    # [N] and of each region [n*n] at the solution (NaN where nothing is observed).
    residual_px_frame: np.ndarray | None = None
    residual_px_region: np.ndarray | None = None
    metric: bool = False

    @property
    def scale(self) -> float:
        return float(np.mean(self.scales))


@dataclass
class CovarianceResult:
    """15x15 marginal covariance of the newest keyframe: orientation, position, velocity,
    b_g, b_a (in that order; orientation and position in the body frame as gtsam defines)."""

    matrix: np.ndarray

    @property
    def diag(self) -> np.ndarray:
        return np.diag(self.matrix)


@dataclass
class Truth:
    """Ground truth of the window for scoring: scale (metric = scale * predicted),
    v_I0 and g_I0 in I0, keyframe poses R_G_Ii, p_G_Ii relative to I0 (origin at I0, G the
    dataset's world rotation), biases at t_new when known."""

    scale: float | None
    v_I0: np.ndarray
    g_I0: np.ndarray
    R_G_Ii: np.ndarray
    p_G_Ii: np.ndarray
    b_g: np.ndarray | None = None
    b_a: np.ndarray | None = None
    # The true IMU positions over the whole window (relative to I0, axes of G) at path_t_ns.
    path_t_ns: np.ndarray | None = None
    path_G: np.ndarray | None = None


@dataclass
class InitResult:
    """One attempt: success or the first failure, with every estimate reached on the way.

    errors: gravity_deg_{linear,refined}, velocity_mps_{linear,refined},
    scale_pct_{linear,refined} (None where not available). timing_ms: per stage and total.
    checks: every acceptance check in pipeline order (evaluated, failed, not reached).
    excitation: the window's IMU signal (also when the window was refused).
    traces: per-iteration evidence {"ransac": [(hypotheses, best inlier ratio)],
    "refine": [(iteration, cost)]} (a re-solve restarts the iteration count).
    """

    seq: str
    t_new_ns: int
    t_new_s: float
    method: str
    model: str
    success: bool
    failure: Failure | None
    window: Window | None = None
    linear: LinearSolution | None = None
    linear_info: dict = field(default_factory=dict)
    refined: RefinedSolution | None = None
    covariance: CovarianceResult | None = None
    truth: Truth | None = None
    errors: dict = field(default_factory=dict)
    timing_ms: dict = field(default_factory=dict)
    params: dict = field(default_factory=dict)
    checks: list[Check] = field(default_factory=list)
    excitation: Excitation | None = None
    traces: dict[str, list[tuple[int, float]]] = field(default_factory=dict)

    def failed_check(self) -> Check | None:
        """The check that ended the attempt (None on success or for an exception)."""
        return next((c for c in self.checks if c.status == "fail"), None)
