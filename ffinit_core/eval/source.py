"""Attempts from the real pipeline, for the protocol: one initializer session per sequence.

A PipelineSource is a small picklable description (model name, option overrides, where the
sequences and the cache are); each process opens its sessions once and keeps them in a
module-level cache, so a process pool does not ship sequences between processes. Attempts of
several methods on the same window (the protocol runs them frame by frame together) share the
session's prediction memo and are each charged the prediction's compute time.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence as Seq
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ffinit_core.errors import ConfigError
from ffinit_core.eval.protocol import Attempt
from ffinit_core.options import InitConfig, resolve_config

#: The process's open sessions and sensor data, the most recently used last: bounded, so a
#: worker serving a long sweep over many sequences (a world sweep's variants) does not grow.
_SESSIONS: OrderedDict[tuple, Any] = OrderedDict()
MAX_SESSIONS = 16


def _cached(key: tuple, make: Any) -> Any:
    """_SESSIONS[key], made by make() when absent; the least recently used dropped."""
    if key in _SESSIONS:
        _SESSIONS.move_to_end(key)
    else:
        _SESSIONS[key] = make()
        while len(_SESSIONS) > MAX_SESSIONS:
            _SESSIONS.popitem(last=False)
    return _SESSIONS[key]


def seq_label(seq: str) -> str:
    """The name a sequence goes by in rows and file names (a path's folder name)."""
    p = Path(seq)
    if len(p.parts) > 1 or seq.startswith("."):
        return p.resolve().name if p.name in ("mav0", "") else p.name
    return seq


@dataclass(frozen=True)
class PipelineSource:
    """``model``: emulator profile or real model name; ``overrides``: option-table values.

    ``frame_stride`` n: attempts at every n-th camera frame only (windows still take their
    keyframes from every frame), recorded in ``params()`` as ``attempt_every``; None: every
    frame, not recorded. ``cache_per_sequence``: the prediction cache of sequence ``label``
    in ``cache_dir/label`` (each sequence's entries together, so one can be deleted alone).
    """

    model: str = "vggt"
    overrides: dict = field(default_factory=dict)
    data_root: str | None = None
    cache_dir: str | None = None
    seqs: dict = field(default_factory=dict)  # label -> what load_sequence is given
    frame_stride: int | None = None
    cache_per_sequence: bool = False

    def __post_init__(self) -> None:
        resolve_config(None, None, self.overrides)  # ConfigError early, naming the option
        if self.frame_stride is not None and (
            isinstance(self.frame_stride, bool) or not isinstance(self.frame_stride, int)
            or self.frame_stride < 1
        ):  # fmt: skip
            raise ConfigError("frame_stride", self.frame_stride, "an integer >= 1 (or None)")

    def with_overrides(self, **changes: Any) -> PipelineSource:
        return replace(self, overrides={**self.overrides, **changes})

    def register(self, seq: str) -> str:
        """Remember how to load ``seq`` (name or path) and return its label."""
        label = seq_label(seq)
        self.seqs[label] = seq
        return label

    def prediction_cache(self, label: str) -> str | None:
        """Where ``label``'s predictions are cached (None: not stored)."""
        if self.cache_dir is None or not self.cache_per_sequence:
            return self.cache_dir
        return str(Path(self.cache_dir) / label)

    def session(self, label: str) -> Any:
        """The process's session on ``label`` (opened once; options come per attempt)."""
        cache = self.prediction_cache(label)
        key = (self.seqs.get(label, label), self.data_root, cache)

        def make() -> Any:
            from ffinit_core.session import open_session

            return open_session(key[0], self.data_root, cache_dir=cache, charge_memo_hits=True)

        return _cached(key, make)

    def sequence(self, label: str) -> Any:
        return self.session(label).sequence

    def config(self, label: str, method: str) -> InitConfig:
        overrides = {**self.overrides, "method": method, "model": self.model}
        return self.session(label).config(overrides)

    def window_s(self, label: str) -> float:
        return float(self.session(label).config(self.overrides).window.window_s)

    def frame_times(self, label: str) -> np.ndarray:
        """The attempt times: every camera frame's, or every ``frame_stride``-th."""
        t_ns = np.asarray(self.sequence(label).frames.t_ns, dtype=np.int64)
        return t_ns if self.frame_stride is None else t_ns[:: self.frame_stride]

    def attempt_fn(self, label: str, method: str, observers: Seq[Any] = ()) -> Attempt:
        session = self.session(label)
        cfg = self.config(label, method)
        obs = tuple(observers)

        def attempt(t_new_ns: int) -> Any:
            return session.attempt(int(t_new_ns), cfg, observers=obs)

        return attempt

    def track_fn(self, label: str, method: str) -> Any:
        """f(InitResult, t_end_ns) -> TrackOutcome: the VIO from the result to t_end_ns on the
        sequence's own data, scored against its truth (``track.evaluate``); the sensor data
        (decoded frames on the model grid) is opened once per process and sequence."""
        from ffinit_core.track.evaluate import track_initialization
        from ffinit_core.track.inputs import sensor_data
        from ffinit_core.track.start import start_from_result

        sequence = self.sequence(label)
        cfg = self.config(label, method)
        key = ("sensor", self.seqs.get(label, label), self.data_root, self.cache_dir)
        data = _cached(key, lambda: sensor_data(sequence, gravity=cfg.gravity))

        def track(result: Any, t_end_ns: int) -> Any:
            return track_initialization(sequence, start_from_result(result), t_end_ns, cfg, data)

        return track

    def params(self) -> dict:
        """What must not change when a run is resumed (sequences may be added)."""
        out = {
            "model": self.model,
            "overrides": dict(sorted(self.overrides.items())),
            "data_root": self.data_root,
        }
        if self.frame_stride is not None:
            out["attempt_every"] = self.frame_stride
        return out
