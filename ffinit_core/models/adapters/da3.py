"""Depth Anything 3 through the ``depth-anything-3`` package (PyPI), any-view models.

DA3 returns per view a z-depth map, a confidence (1 + exp, >= 1, like VGGT), world-to-camera
extrinsics and intrinsics, in a world frame anchored at a reference view that the package
may choose itself ("saddle_balanced"). We ask for reference ``first`` and, whatever it does,
re-anchor to the first keyframe from the predicted poses: p_C0 = T_C0_W T_W_Ci K_i^-1 d [u,v,1].
The network is built from the package's own config registry and run directly on the
model-grid images (ImageNet-normalised RGB), so the output is on the model grid by
construction; the package's high-level ``inference`` (PIL preprocessing, resizing to 504,
exports) is not used.

Install: ``pip install torch==2.13.0`` (or a CUDA build), then
``pip install --no-deps depth-anything-3 && pip install einops addict omegaconf safetensors``
(its full dependency list pins numpy < 2 and pulls xformers, open3d, gradio...; the network
needs only these). Weights: ``--weights`` a ``model.safetensors`` of DA3-SMALL/BASE/LARGE/GIANT
(the folder's ``config.json`` names the preset), or the Hugging Face cache.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ffinit_core.errors import ConfigError
from ffinit_core.models.adapters import convert as cv
from ffinit_core.models.adapters.common import (
    ModelUnavailable,
    TorchAdapter,
    import_or_explain,
    load_state_dict,
    to_numpy,
)

if TYPE_CHECKING:  # pragma: no cover
    from ffinit_core.camera import PinholeGrid

PACKAGE_HINT = (
    "the depth-anything-3 package: pip install --no-deps depth-anything-3 && "
    "pip install einops addict omegaconf safetensors"
)
#: preset -> Hugging Face repository of its weights.
PRESETS = {
    "da3-small": "depth-anything/DA3-SMALL",
    "da3-base": "depth-anything/DA3-BASE",
    "da3-large": "depth-anything/DA3-LARGE",
    "da3-giant": "depth-anything/DA3-GIANT",
}
DEFAULT_PRESET = "da3-large"
IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)


class DA3Adapter(TorchAdapter):
    """``da3`` / ``da3:<preset>``: Depth Anything 3 any-view model on the model grid.

    intrinsics: ``predicted`` (default: the model's own K, as a model without intrinsic
    input would be used) or ``grid`` (unproject with the model-grid K).
    random_init: build the network with random weights (tests; no checkpoint read).
    """

    name = "da3"

    def __init__(
        self,
        preset: str | None = None,
        weights: Path | str | None = None,
        device: str = "auto",
        allow_download: bool = False,
        intrinsics: str = "predicted",
        random_init: bool = False,
    ) -> None:
        super().__init__(device)
        if intrinsics not in ("predicted", "grid"):
            raise ConfigError("intrinsics", intrinsics, "predicted or grid")
        self.intrinsics = intrinsics
        cfg_mod = import_or_explain("depth_anything_3.cfg", self.name, PACKAGE_HINT)
        reg = import_or_explain("depth_anything_3.registry", self.name, PACKAGE_HINT)
        ckpt = None
        if not random_init:
            repo = PRESETS.get(preset or DEFAULT_PRESET, PRESETS[DEFAULT_PRESET])
            ckpt = self._checkpoint(weights, allow_download, repo)
            preset = preset or _preset_from_config(ckpt.parent)
        preset = preset or DEFAULT_PRESET
        if preset not in reg.MODEL_REGISTRY:
            raise ConfigError("model", f"da3:{preset}", f"one of da3:{sorted(reg.MODEL_REGISTRY)}")
        self.preset = preset
        net = cfg_mod.create_object(cfg_mod.load_config(reg.MODEL_REGISTRY[preset]))
        if ckpt is not None:
            state = load_state_dict(ckpt, self.name)
            # The package's wrapper module keeps the network as ``.model``.
            state = {
                k[len("model.") :] if k.startswith("model.") else k: v for k, v in state.items()
            }
            try:
                net.load_state_dict(state, strict=True)
            except RuntimeError as exc:
                raise ModelUnavailable(
                    self.name, f"weights {ckpt} that fit preset {preset} ({str(exc)[:200]})"
                ) from exc
        self._use(net, f"{preset}:{ckpt.name if ckpt is not None else 'random'}")

    def _forward(self, images: np.ndarray, camera: PinholeGrid) -> dict[str, np.ndarray]:
        torch = self.torch
        rgb = cv.gray_to_rgb01(images)
        rgb = (rgb - IMAGENET_MEAN[:, None, None]) / IMAGENET_STD[:, None, None]
        x = torch.from_numpy(rgb)[None].to(self.device)
        with torch.no_grad(), self._autocast():
            out = self.net(x, None, None, [], False, False, "first")
        raw = {k: to_numpy(out[k])[0] for k in ("depth", "depth_conf", "extrinsics", "intrinsics")}
        if self.intrinsics == "grid":
            raw["intrinsics"] = np.broadcast_to(
                np.asarray(camera.K, float), raw["intrinsics"].shape
            )
        return raw

    @staticmethod
    def convert(
        raw: dict[str, np.ndarray], camera: PinholeGrid
    ) -> tuple[np.ndarray, np.ndarray, dict]:
        """depth [N,h,w], depth_conf [N,h,w], extrinsics (w2c) [N,3|4,4], intrinsics [N,3,3]."""
        depth = np.asarray(raw["depth"], dtype=np.float64)
        if depth.ndim == 4:  # [N,h,w,1]
            depth = depth[..., 0]
        h, w = depth.shape[1:]
        K = np.asarray(raw["intrinsics"], dtype=np.float64)
        conf = np.asarray(raw["depth_conf"], dtype=np.float64)
        # Points at the model's own resolution (each on its true ray), then nearest cells.
        points = cv.depth_to_C0(depth, K, raw["extrinsics"])
        points, conf, depth = cv.on_grid(camera, points, conf, depth)
        points, conf = cv.finalize(points, conf, points_own_z=depth)
        if (h, w) != (camera.height, camera.width):
            K = cv.scale_intrinsics(K, (h, w), (camera.height, camera.width))
        meta = {"intrinsics_used": K, "source": "depth+extrinsics"}
        meta.update(cv.camera_poses_meta(cv.invert_rigid(cv.as_4x4(raw["extrinsics"]))))
        return points, conf, meta


def _preset_from_config(folder: Path) -> str | None:
    """The preset a saved checkpoint folder names in its config.json (hub mixin layout)."""
    cfg = folder / "config.json"
    if not cfg.is_file():
        return None
    try:
        name = json.loads(cfg.read_text()).get("model_name")
    except (OSError, json.JSONDecodeError, AttributeError):
        return None
    return name if isinstance(name, str) else None
