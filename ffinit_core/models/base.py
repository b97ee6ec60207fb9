"""The point-map model protocol: what every model (emulated or real) returns.

A model takes the N keyframe images of a window on the model grid and returns, for each
keyframe, an organised point map in the C0 optical frame (x right, y down, z forward) with
one unknown scale shared by the window, and a confidence (>= 0; invalid cells 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from ffinit_core.camera import PinholeGrid


@dataclass
class Prediction:
    """points_C0 [N,H,W,3] float32, conf [N,H,W] float32 (0 = invalid), model name, meta.

    meta["true_scale"] (emulator only): metric = true_scale * predicted, for scoring.
    meta["profile"], meta["seed"], meta["t_ns"] (list of keyframe times) when known.
    meta["R_C0_Ci"] [N,3,3], meta["p_C0_Ci"] [N,3] (when the model has a camera head): the
    predicted camera poses of the keyframes in C0, positions at the map's (predicted) scale
    (``camera_poses``; LC aligns them with the IMU, ``depth_maps`` uses them).
    """

    points_C0: np.ndarray
    conf: np.ndarray
    model: str
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return int(self.points_C0.shape[0])


class PointMapModel(Protocol):
    """``predict(images [N,H,W] uint8, camera, t_ns [N]) -> Prediction``.

    name: e.g. "emulator:vggt", "da3", "vggt", "pi3". key(): a string naming the model,
    its profile / weights and preprocessing, used in prediction-cache keys.
    t_ns lets the emulator look up true depth and poses; real models ignore it.
    """

    name: str

    def key(self) -> str: ...

    def predict(self, images: np.ndarray, camera: PinholeGrid, t_ns: np.ndarray) -> Prediction: ...


def camera_poses(pred: Prediction) -> tuple[np.ndarray, np.ndarray] | None:
    """The prediction's camera poses (R_C0_Ci [N,3,3], p_C0_Ci [N,3] at the predicted scale),
    or None when the model gives none."""
    R, p = pred.meta.get("R_C0_Ci"), pred.meta.get("p_C0_Ci")
    if R is None or p is None:
        return None
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
    if R.shape[0] != pred.num_frames or p.shape[0] != pred.num_frames:
        return None
    return R, p


def depth_maps(pred: Prediction, conf_threshold: float = 0.0) -> np.ndarray | None:
    """Per-keyframe depth [N,H,W]: z of each frame's point map in its own predicted camera,
    z_i = e_z . R_C0_Ci^T (P_C0 - p_C0_Ci), at the predicted scale; NaN where the
    confidence is 0 or below conf_threshold. None without camera poses.

    The same prediction FF uses (no second model): for the emulator this is the depth it
    drew, with the map's errors; a real model's depth head would give it directly.
    """
    poses = camera_poses(pred)
    if poses is None:
        return None
    R, p = poses
    P = np.asarray(pred.points_C0, dtype=np.float64) - p[:, None, None, :]
    z = np.einsum("nhwk,nk->nhw", P, R[:, :, 2])  # (R^T P)_z: column 2 of R dotted with P
    conf = np.asarray(pred.conf)
    z[(conf <= 0) | (conf < conf_threshold)] = np.nan
    return z
