"""What every real-model adapter shares: lazy torch, device choice, weights lookup, predict().

Nothing here imports torch at module import time: ``ffinit_core`` must import and run on a
machine without it (replaying cached predictions). An adapter imports torch and the model's
own package when it is constructed, and says exactly what to install when they are missing.
Weights come from ``--weights PATH`` or the user's Hugging Face cache; nothing is downloaded
unless ``allow_download`` is set.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ffinit_core.errors import ConfigError, DataError
from ffinit_core.models.base import Prediction

if TYPE_CHECKING:  # pragma: no cover
    from ffinit_core.camera import PinholeGrid

TORCH_HINT = (
    "torch (pip install 'ffinit[models]', or a CUDA build of torch <= 2.13 for your GPU "
    "following the PyTorch install guide)"
)


class ModelUnavailable(ConfigError):
    """A real model cannot be built here: package, weights or device missing. Says what to do."""

    def __init__(self, model: str, what: str):
        super().__init__("model", model, what)


def import_or_explain(module: str, model: str, how: str) -> Any:
    """Import ``module`` or raise ModelUnavailable saying what to install and from where."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise ModelUnavailable(
            model, f"the Python module {module!r} ({exc.name or exc}); install {how}"
        ) from exc


def require_torch(model: str) -> Any:
    return import_or_explain("torch", model, TORCH_HINT)


def choose_device(device: str, model: str) -> str:
    """``auto`` -> ``cuda`` when a CUDA device is visible, else ``cpu``; explicit names checked."""
    torch = require_torch(model)
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError("device", device, "a visible CUDA device (or --device cpu / auto)")
    if not (device == "cpu" or device.startswith("cuda") or device == "mps"):
        raise ConfigError("device", device, "auto, cpu, cuda or cuda:N")
    return device


def resolve_weights(
    model: str,
    weights: Path | str | None,
    repo_id: str,
    filenames: tuple[str, ...],
    allow_download: bool,
) -> Path:
    """The checkpoint file to load.

    ``weights`` may be a checkpoint file or a folder holding one of ``filenames``. Without
    it, the Hugging Face cache is searched for ``repo_id`` (local files only unless
    ``allow_download``); a clear ModelUnavailable names every option when nothing is found.
    """
    if weights is not None:
        path = Path(weights).expanduser()
        if path.is_file():
            return path
        if path.is_dir():
            for name in filenames:
                if (path / name).is_file():
                    return path / name
            raise DataError(path, None, f"a folder holding one of {', '.join(filenames)}")
        raise DataError(path, None, "a checkpoint file or a folder holding one (--weights)")
    try:
        hub = importlib.import_module("huggingface_hub")
    except ImportError:
        hub = None
    if hub is not None:
        for name in filenames:
            try:
                found = hub.hf_hub_download(repo_id, name, local_files_only=not allow_download)
                return Path(found)
            except Exception:  # noqa: BLE001 - not in the cache (or offline): try the next name
                continue
    where = "in the Hugging Face cache" if hub is not None else "(huggingface_hub not installed)"
    raise ModelUnavailable(
        model,
        f"weights: pass --weights PATH (a {' or '.join(filenames)} checkpoint of {repo_id}), "
        f"or have {repo_id} {where}, or add --allow-download",
    )


def load_state_dict(path: Path, model: str) -> dict:
    """A checkpoint's state dict (safetensors or torch pickle loaded as weights only)."""
    torch = require_torch(model)
    if path.suffix == ".safetensors":
        st = import_or_explain("safetensors.torch", model, "safetensors (pip install safetensors)")
        return st.load_file(str(path))
    state = torch.load(str(path), map_location="cpu", weights_only=True)
    if isinstance(state, dict) and "model" in state and isinstance(state["model"], dict):
        state = state["model"]
    return state


def check_images(images: np.ndarray, camera: PinholeGrid, model: str) -> None:
    """The adapters run on the model grid: the images must already have its size."""
    shape = np.shape(images)
    if len(shape) not in (3, 4) or shape[1:3] != (camera.height, camera.width):
        raise ConfigError(
            "images",
            f"shape {shape}",
            f"[N,{camera.height},{camera.width}] images on the model grid of {model}",
        )
    if camera.height % 14 or camera.width % 14:
        raise ConfigError(
            "camera",
            f"{camera.width}x{camera.height}",
            f"a model grid whose sides are multiples of the ViT patch (14) for {model}",
        )


class TorchAdapter:
    """Base of the real-model adapters: subclasses give ``_forward`` and ``convert``.

    ``_forward(images, camera) -> dict of numpy arrays`` (the model's raw outputs, batch
    dimension removed); ``convert(raw, camera) -> (points_C0, conf, meta)`` is pure numpy.
    A subclass's constructor finds its checkpoint (``_checkpoint``: ``--weights``, else
    ``repo_id`` in the Hugging Face cache, the names ``weight_files`` in this order) before
    it builds the network, then loads it (``_load``, or ``_use`` for weights of its own).
    """

    name = "real"
    repo_id = ""
    weight_files: tuple[str, ...] = ("model.safetensors", "model.pt")

    def __init__(self, device: str = "auto") -> None:
        self.torch = require_torch(self.name)
        self.device = choose_device(device, self.name)
        self.weights_id = ""

    def _checkpoint(
        self, weights: Path | str | None, allow_download: bool, repo_id: str | None = None
    ) -> Path:
        return resolve_weights(
            self.name, weights, repo_id or self.repo_id, self.weight_files, allow_download
        )

    def _load(self, net: Any, checkpoint: Path, strict: bool = True) -> None:
        """The network with the checkpoint's state dict, on the device, in eval mode."""
        net.load_state_dict(load_state_dict(checkpoint, self.name), strict=strict)
        self._use(net, checkpoint.name)

    def _use(self, net: Any, weights_id: str) -> None:
        self.weights_id = weights_id
        self.net = net.to(self.device).eval()

    def key(self) -> str:
        return f"{self.name}:{self.weights_id}" if self.weights_id else self.name

    def _forward(self, images: np.ndarray, camera: PinholeGrid) -> dict[str, np.ndarray]:
        raise NotImplementedError

    @staticmethod
    def convert(
        raw: dict[str, np.ndarray], camera: PinholeGrid
    ) -> tuple[np.ndarray, np.ndarray, dict]:
        raise NotImplementedError

    def _autocast(self) -> Any:
        import contextlib

        torch = self.torch
        if self.device.startswith("cuda"):
            bf16 = torch.cuda.is_bf16_supported()
            return torch.autocast("cuda", dtype=torch.bfloat16 if bf16 else torch.float16)
        return contextlib.nullcontext()

    def predict(self, images: np.ndarray, camera: PinholeGrid, t_ns: np.ndarray) -> Prediction:
        check_images(images, camera, self.name)
        raw = self._forward(np.asarray(images), camera)
        points, conf, meta = self.convert(raw, camera)
        meta = {
            **meta,
            "t_ns": [int(t) for t in np.asarray(t_ns).ravel()],
            "weights": self.weights_id,
            "device": self.device,
        }
        return Prediction(points_C0=points, conf=conf, model=self.name, meta=meta)


def to_numpy(x: Any) -> np.ndarray:
    """A torch tensor (any device / dtype) or array -> float64 numpy, batch kept."""
    if hasattr(x, "detach"):
        x = x.detach().float().cpu().numpy()
    return np.asarray(x, dtype=np.float64)
