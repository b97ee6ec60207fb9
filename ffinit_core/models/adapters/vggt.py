"""VGGT through the user's own installation of the ``vggt`` project (facebookresearch/vggt).

VGGT returns world points in the frame of the first input camera with a confidence
1 + exp(.) >= 1, depth maps, and a pose encoding from which ``pose_encoding_to_extri_intri``
gives world-to-camera extrinsics. The paper uses the point head; we use it too and still
re-anchor with the predicted extrinsic of frame 0 (identity for VGGT, but the protocol must
not depend on that). ``source="depth"`` builds the points from the depth head and cameras
instead. Images go in as [N,3,H,W] RGB in [0, 1] on the model grid (518 wide, multiples of 14).

Install: clone the vggt project from GitHub and ``pip install -e .`` in it (with torch);
weights ``--weights model.pt`` of facebook/VGGT-1B, or that repository in the Hugging Face
cache.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ffinit_core.errors import ConfigError
from ffinit_core.models.adapters import convert as cv
from ffinit_core.models.adapters.common import TorchAdapter, import_or_explain, to_numpy

if TYPE_CHECKING:  # pragma: no cover
    from ffinit_core.camera import PinholeGrid

PACKAGE_HINT = (
    "the vggt project: git clone the facebookresearch/vggt repository from GitHub and run "
    "pip install -e . inside it"
)
REPO_ID = "facebook/VGGT-1B"


class VGGTAdapter(TorchAdapter):
    """``vggt``: VGGT-1B point head (default) or depth head + cameras, re-anchored to C0."""

    name = "vggt"
    repo_id = REPO_ID
    weight_files = ("model.pt", "model.safetensors")

    def __init__(
        self,
        weights: Path | str | None = None,
        device: str = "auto",
        allow_download: bool = False,
        source: str = "points",
    ) -> None:
        super().__init__(device)
        if source not in ("points", "depth"):
            raise ConfigError("source", source, "points or depth")
        self.source = source
        models = import_or_explain("vggt.models.vggt", self.name, PACKAGE_HINT)
        self.pose_enc = import_or_explain("vggt.utils.pose_enc", self.name, PACKAGE_HINT)
        ckpt = self._checkpoint(weights, allow_download)
        self._load(models.VGGT(), ckpt)

    def _forward(self, images: np.ndarray, camera: PinholeGrid) -> dict[str, np.ndarray]:
        torch = self.torch
        x = torch.from_numpy(cv.gray_to_rgb01(images)).to(self.device)
        with torch.no_grad(), self._autocast():
            out = self.net(x)
        extr, intr = self.pose_enc.pose_encoding_to_extri_intri(out["pose_enc"], x.shape[-2:])
        raw = {
            "world_points": to_numpy(out["world_points"])[0],
            "world_points_conf": to_numpy(out["world_points_conf"])[0],
            "depth": to_numpy(out["depth"])[0],
            "depth_conf": to_numpy(out["depth_conf"])[0],
            "extrinsics": to_numpy(extr)[0],
            "intrinsics": to_numpy(intr)[0],
        }
        raw["source"] = np.array(self.source)
        return raw

    @staticmethod
    def convert(
        raw: dict[str, np.ndarray], camera: PinholeGrid
    ) -> tuple[np.ndarray, np.ndarray, dict]:
        """world_points [N,h,w,3] + conf, or depth [N,h,w(,1)] + conf, extrinsics (w2c)."""
        source = str(raw.get("source", "points"))
        T_Ci_W = cv.as_4x4(raw["extrinsics"])
        if source == "depth":
            depth = np.asarray(raw["depth"], dtype=np.float64)
            depth = depth[..., 0] if depth.ndim == 4 else depth
            points = cv.depth_to_C0(depth, raw["intrinsics"], T_Ci_W)
            conf, own_z = np.asarray(raw["depth_conf"]), depth
        else:
            pts_W = np.asarray(raw["world_points"], dtype=np.float64)
            points = cv.world_points_to_C0(pts_W, cv.invert_rigid(T_Ci_W[0]))
            own_z = np.stack(
                [cv.apply_transform(T_Ci_W[i], pts_W[i])[..., 2] for i in range(len(pts_W))]
            )
            conf = np.asarray(raw["world_points_conf"])
        points, conf, own_z = cv.on_grid(camera, points, conf, own_z)
        points, conf = cv.finalize(points, conf, points_own_z=own_z)
        return points, conf, {"source": source, **cv.camera_poses_meta(cv.invert_rigid(T_Ci_W))}
