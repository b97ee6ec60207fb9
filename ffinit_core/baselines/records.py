"""The stage records of the baselines (reported to observers under the names in
``init.records.STAGES``), plain data like the initializer's own records.

Frames as in init/records.py: I0/C0 the oldest keyframe (Dong-Si: its oldest selected pose),
G gravity-aligned with the yaw of I0, origin at I0. Depths are z in a frame's own camera.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class PoseSelection:
    """Dong-Si's pose times and features, chosen over the window's frames (OpenVINS rule).

    frame_index [P], t_ns [P]: the selected pose frames (ascending, the newest frame last);
    features [T]: indices into the window's FrameTracks of the features used;
    num_meas [T]: how many of each feature's observations the rule accepted;
    min_meas: the observations a feature needed (max(2, floor(window s)));
    rotation_deg: integrated gyro rotation over [oldest pose, newest].
    """

    frame_index: np.ndarray
    t_ns: np.ndarray
    features: np.ndarray
    num_meas: np.ndarray
    min_meas: int
    rotation_deg: float


@dataclass
class DepthPriors:
    """The model's depth at the tracked features' keyframe observations (dep_ab, dep_const).

    track [M] index into the keyframe tracks; frame [M] keyframe index; pixel [M,2] on the
    model grid; depth [M] predicted depth (z in that keyframe's own camera, predicted scale).
    """

    track: np.ndarray
    frame: np.ndarray
    pixel: np.ndarray
    depth: np.ndarray

    def __len__(self) -> int:
        return int(self.track.shape[0])


@dataclass
class DepthAffine:
    """Per-keyframe affine of the predicted depth: metric z = a d + b (dep_ab; dep_const has
    b = 0). frame [k] keyframes that carry a pair; a [k], b [k] (m); stage "linear" (closed
    form) or "refined" (after the VI-BA)."""

    frame: np.ndarray
    a: np.ndarray
    b: np.ndarray
    stage: str


@dataclass
class AlignedTrajectory:
    """LC: the model's up-to-scale camera trajectory aligned with the IMU (VINS-Mono).

    R_G_Ci [N,3,3], p_G_Ci [N,3] (metric: the predicted positions times scale) of the
    keyframe cameras in G (origin at I0); v_G_Ii [N,3] the aligned body velocities;
    scale s (metric = s * predicted); b_g [3] the gyroscope bias of the rotation step and
    its rotation residual (rad, RMS over the keyframe pairs); g_norm_free: |g| of the
    unconstrained alignment before the tangent-space refinement.
    """

    R_G_Ci: np.ndarray
    p_G_Ci: np.ndarray
    v_G_Ii: np.ndarray
    scale: float
    b_g: np.ndarray
    rotation_residual_rad: float
    g_norm_free: float
