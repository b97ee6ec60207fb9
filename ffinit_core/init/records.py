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

CATEGORIES = ("obs", "lin", "nl", "cov", "error")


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
    load: Any = field(default=None, repr=False, compare=False)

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
    its inlier ratio (ransac_select = inliers) or its refit RMS residual (residual)."""

    inlier_mask: np.ndarray
    inlier_ratio: float
    iterations: int
    best_score: float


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


@dataclass
class InitResult:
    """One attempt: success or the first failure, with every estimate reached on the way.

    errors: gravity_deg_{linear,refined}, velocity_mps_{linear,refined},
    scale_pct_{linear,refined} (None where not available). timing_ms: per stage and total.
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
