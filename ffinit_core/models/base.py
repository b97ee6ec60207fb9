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
