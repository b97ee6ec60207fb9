"""Attempts from the real pipeline: sequence catalog + model factory + InitConfig.

A PipelineSource is a small picklable description (names and overrides); each process loads
its sequences and models once and keeps them in a module-level cache, so a process pool does
not ship sequences between processes.
"""

from __future__ import annotations

import time
from collections.abc import Sequence as Seq
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ffinit_core.eval.protocol import Attempt
from ffinit_core.init.config import InitConfig

_SEQUENCES: dict[tuple[str, str | None], Any] = {}
_MODELS: dict[tuple, Any] = {}


class SharedPrediction:
    """Wraps a model so that attempts of several methods on the same window (the protocol
    runs them frame by frame together) compute the prediction once. Attempts that reuse it
    are charged its compute time (``_charge_shared_prediction``), so runtimes stay those of
    each method alone.

    The key is the keyframe times and the model-grid camera; hits return copies so no
    method can change what another sees. The emulator is deterministic per window, so this
    changes timings only.
    """

    def __init__(self, inner: Any, size: int = 2):
        self.inner = inner
        self.name = getattr(inner, "name", "model")
        self.size = size
        self._memo: dict[tuple, tuple[Any, float]] = {}
        #: (hit, ms the prediction took when it was computed) of the last predict call
        self.last: tuple[bool, float] = (False, 0.0)

    def key(self) -> str:
        return self.inner.key()

    def __getattr__(self, attr: str) -> Any:  # everything else is the inner model's
        return getattr(self.inner, attr)

    def predict(self, images: np.ndarray, camera: Any, t_ns: np.ndarray) -> Any:
        K = getattr(camera, "K", None)
        key = (
            tuple(int(t) for t in np.asarray(t_ns).ravel()),
            getattr(camera, "width", None),
            getattr(camera, "height", None),
            None if K is None else tuple(np.asarray(K, float).ravel()),
        )
        hit = key in self._memo
        if not hit:
            while len(self._memo) >= self.size:
                self._memo.pop(next(iter(self._memo)))
            t0 = time.perf_counter()
            pred = self.inner.predict(images, camera, t_ns)
            self._memo[key] = (pred, 1e3 * (time.perf_counter() - t0))
        pred, ms = self._memo[key]
        self.last = (hit, ms)
        return _copy_prediction(pred)


def _charge_shared_prediction(result: Any, last: tuple[bool, float]) -> None:
    """Per-attempt cost as if the method ran alone: a reused prediction is charged the time
    it took to compute (the paper's runtime comparison includes inference in every method).
    """
    hit, ms = last
    timing = getattr(result, "timing_ms", None)
    if not hit or not timing or "prediction" not in timing:
        return
    extra = ms - float(timing["prediction"])
    timing["prediction"] = ms
    if "total" in timing:
        timing["total"] = float(timing["total"]) + extra


def _copy_prediction(pred: Any) -> Any:
    from ffinit_core.models.base import Prediction

    return Prediction(
        np.array(pred.points_C0, copy=True),
        np.array(pred.conf, copy=True),
        pred.model,
        dict(pred.meta),
    )


def seq_label(seq: str) -> str:
    """The name a sequence goes by in rows and file names (a path's folder name)."""
    p = Path(seq)
    if len(p.parts) > 1 or seq.startswith("."):
        return p.resolve().name if p.name in ("mav0", "") else p.name
    return seq


@dataclass(frozen=True)
class PipelineSource:
    """``model``: emulator profile or real model name; ``overrides``: InitConfig fields."""

    model: str = "vggt"
    overrides: dict = field(default_factory=dict)
    data_root: str | None = None
    cache_dir: str | None = None
    seqs: dict = field(default_factory=dict)  # label -> what load_sequence is given

    def __post_init__(self) -> None:
        InitConfig.for_dataset("tumvi", **self.overrides)  # ConfigError early, naming the field

    def with_overrides(self, **changes: Any) -> PipelineSource:
        return PipelineSource(
            self.model, {**self.overrides, **changes}, self.data_root, self.cache_dir, self.seqs
        )

    def register(self, seq: str) -> str:
        """Remember how to load ``seq`` (name or path) and return its label."""
        label = seq_label(seq)
        self.seqs[label] = seq
        return label

    def sequence(self, label: str) -> Any:
        key = (self.seqs.get(label, label), self.data_root)
        if key not in _SEQUENCES:
            from ffinit_core.io.catalog import load_sequence

            _SEQUENCES[key] = load_sequence(key[0], self.data_root)
        return _SEQUENCES[key]

    def config(self, label: str, method: str) -> InitConfig:
        seq = self.sequence(label)
        return InitConfig.for_dataset(
            seq.dataset, **{**self.overrides, "method": method, "model": self.model}
        )

    def window_s(self, label: str) -> float:
        return float(InitConfig.for_dataset("tumvi", **self.overrides).window_s)

    def frame_times(self, label: str) -> np.ndarray:
        return np.asarray(self.sequence(label).frames.t_ns, dtype=np.int64)

    def _model(self, label: str, cfg: InitConfig) -> Any:
        key = (self.seqs.get(label, label), self.data_root, cfg.model, cfg.seed, self.cache_dir)
        if key not in _MODELS:
            from ffinit_core.models.factory import make_model

            inner = make_model(cfg.model, self.sequence(label), cfg.seed, self.cache_dir)
            _MODELS[key] = SharedPrediction(inner)
        return _MODELS[key]

    def attempt_fn(self, label: str, method: str, observers: Seq[Any] = ()) -> Attempt:
        from ffinit_core.init import pipeline

        seq = self.sequence(label)
        cfg = self.config(label, method)
        model = self._model(label, cfg)
        obs = tuple(observers)

        def attempt(t_new_ns: int) -> Any:
            model.last = (False, 0.0)
            result = pipeline.initialize(seq, int(t_new_ns), cfg, model=model, observers=obs)
            _charge_shared_prediction(result, model.last)
            return result

        return attempt

    def params(self) -> dict:
        """What must not change when a run is resumed (sequences may be added)."""
        return {
            "model": self.model,
            "overrides": dict(sorted(self.overrides.items())),
            "data_root": self.data_root,
        }
