"""π³ / Pi3X through the user's own installation of the ``pi3`` project (yyfz/Pi3).

Pi3X is reference-free: its world frame is arbitrary, so the re-anchoring to the first
keyframe is essential. It returns ``points`` [N,H,W,3] in that world, ``local_points`` in each
camera, ``camera_poses`` camera-to-world (OpenCV) and ``conf`` logits. We give it the
model-grid intrinsics (its conditional intrinsics input, the reason the paper uses Pi3X),
map the logits to the VGGT scale 1 + exp(logit) (= 1 / (1 - sigmoid)), so the protocol's
confidence thresholds mean the same, and express the points in C0:
p_C0 = T_W_C0^-1 p_W.

Install: clone the Pi3 project from GitHub and ``pip install -e .`` in it (or put it on
PYTHONPATH); weights ``--weights model.safetensors`` of yyfz233/Pi3X, or that repository in
the Hugging Face cache.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ffinit_core.models.adapters import convert as cv
from ffinit_core.models.adapters.common import TorchAdapter, import_or_explain, to_numpy

if TYPE_CHECKING:  # pragma: no cover
    from ffinit_core.camera import PinholeGrid

PACKAGE_HINT = (
    "the Pi3 project: git clone the yyfz/Pi3 repository from GitHub and run pip install -e . "
    "inside it (or add it to PYTHONPATH)"
)
REPO_ID = "yyfz233/Pi3X"


class Pi3XAdapter(TorchAdapter):
    """``pi3``: Pi3X conditioned on the model-grid intrinsics, re-anchored to C0."""

    name = "pi3"
    repo_id = REPO_ID

    def __init__(
        self,
        weights: Path | str | None = None,
        device: str = "auto",
        allow_download: bool = False,
        give_intrinsics: bool = True,
    ) -> None:
        super().__init__(device)
        self.give_intrinsics = give_intrinsics
        models = import_or_explain("pi3.models.pi3x", self.name, PACKAGE_HINT)
        ckpt = self._checkpoint(weights, allow_download)
        # strict=False as the project's own loader: the multimodal branch may be absent.
        self._load(models.Pi3X(use_multimodal=give_intrinsics), ckpt, strict=False)

    def _forward(self, images: np.ndarray, camera: PinholeGrid) -> dict[str, np.ndarray]:
        torch = self.torch
        x = torch.from_numpy(cv.gray_to_rgb01(images))[None].to(self.device)
        kwargs = {}
        if self.give_intrinsics:
            K = np.broadcast_to(np.asarray(camera.K, dtype=np.float32), (1, len(images), 3, 3))
            kwargs["intrinsics"] = torch.from_numpy(np.ascontiguousarray(K)).to(self.device)
        with torch.no_grad(), self._autocast():
            out = self.net(imgs=x, **kwargs)
        return {k: to_numpy(out[k])[0] for k in ("points", "local_points", "camera_poses", "conf")}

    @staticmethod
    def convert(
        raw: dict[str, np.ndarray], camera: PinholeGrid
    ) -> tuple[np.ndarray, np.ndarray, dict]:
        """points [N,h,w,3] (world), local_points, camera_poses (c2w) [N,4,4], conf logits."""
        T_W_Ci = cv.as_4x4(raw["camera_poses"])
        points = cv.world_points_to_C0(raw["points"], T_W_Ci[0])
        logits = np.asarray(raw["conf"], dtype=np.float64)
        logits = logits[..., 0] if logits.ndim == 4 else logits
        conf = cv.conf_from_logits(logits)
        own_z = np.asarray(raw["local_points"], dtype=np.float64)[..., 2]
        points, conf, own_z = cv.on_grid(camera, points, conf, own_z)
        points, conf = cv.finalize(points, conf, points_own_z=own_z)
        meta = {"source": "points+camera_poses", "conf_mapping": "1+exp(logit)"}
        return points, conf, {**meta, **cv.camera_poses_meta(T_W_Ci)}
