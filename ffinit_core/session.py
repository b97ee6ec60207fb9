"""The initializer session: built once from a sequence and options, then asked to initialize.

OpenVINS's ``InertialInitializer`` is the model: ``InitializerSession(sequence, base=...)``
owns the sequence, its point-map models (one per name and seed, built on first use), one
prediction memo per model, and the attempt times of every window length (the one place they
are computed); ``attempt(t_new_ns, config, observers)`` runs one attempt of the registered
method and never raises for a bad attempt. The app's worker and the evaluation both use it.

    from ffinit_core.session import open_session
    session = open_session("room1")
    result = session.attempt(session.attempt_times()[40])

``open_session`` / ``load_sequence`` resolve ``--seq`` like every CLI (shipped samples are
rendered on demand: importing this module registers the simulator with the catalog).
"""

from __future__ import annotations

import logging
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import ffinit_core.sim  # noqa: F401 - registers the sample renderer with the catalog
from ffinit_core.init.records import InitResult
from ffinit_core.init.window import attempt_times
from ffinit_core.io import catalog
from ffinit_core.methods import get_method, method_names
from ffinit_core.options import InitConfig, resolve_config
from ffinit_core.pipeline import initialize

log = logging.getLogger(__name__)


def load_sequence(seq: str | Path, data_root: str | Path | None = None) -> Any:
    """``--seq`` resolved and read (samples rendered on demand)."""
    return catalog.load_sequence(seq, data_root)


class PredictionMemo:
    """A model wrapper keeping the last predictions, keyed by keyframe times and model grid.

    Re-running a window with other parameters (K, thresholds, grid, method) or with several
    methods reuses the prediction: what makes a UI change fast and a compare cheap. Models
    are deterministic per (name, seed) and window, so a hit returns what a new call would.
    The arrays are made read-only, so no method can change what another one sees.
    ``last`` = (hit, ms the prediction took when it was computed) of the latest call.
    """

    def __init__(self, inner: Any, size: int = 4):
        self.inner = inner
        self.name = getattr(inner, "name", "model")
        self.size = size
        self.hits = 0
        self.last: tuple[bool, float] = (False, 0.0)
        self._memo: OrderedDict[tuple, tuple[Any, float]] = OrderedDict()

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
        if key in self._memo:
            self.hits += 1
            self._memo.move_to_end(key)
            pred, ms = self._memo[key]
            self.last = (True, ms)
            return pred
        t0 = time.perf_counter()
        pred = self.inner.predict(images, camera, t_ns)
        ms = 1e3 * (time.perf_counter() - t0)
        for arr in (getattr(pred, "points_C0", None), getattr(pred, "conf", None)):
            if isinstance(arr, np.ndarray):
                arr.flags.writeable = False
        self._memo[key] = (pred, ms)
        while len(self._memo) > self.size:
            self._memo.popitem(last=False)
        self.last = (False, ms)
        return pred


class InitializerSession:
    """One sequence, its models and memo, and attempts on it (see module doc).

    base: option overrides every attempt starts from (names of the option table);
    config_file: a YAML file of options (the resolver's middle layer); cache_dir: the
    prediction cache; make_model(name, sequence, seed, cache_dir): the model factory
    (default models.factory.make_model; tests pass stand-ins); charge_memo_hits: a reused
    prediction is charged the time it took to compute (the evaluation: each method's runtime
    as if it ran alone, as the paper's runtime comparison does); initialize: the attempt
    function (default pipeline.initialize; the app's tests pass constructed attempts).
    """

    def __init__(
        self,
        sequence: Any,
        *,
        base: dict[str, Any] | None = None,
        config_file: str | Path | None = None,
        cache_dir: str | Path | None = None,
        make_model: Callable[..., Any] | None = None,
        memo_size: int = 4,
        charge_memo_hits: bool = False,
        initialize: Callable[..., InitResult] = initialize,
    ):
        self.sequence = sequence
        self._initialize = initialize
        self.cache_dir = None if cache_dir is None else str(cache_dir)
        self._file = resolve_config(None, config_file).to_dict() if config_file else {}
        self.base = dict(base or {})
        self._make_model = make_model
        self.memo_size = memo_size
        self.charge_memo_hits = charge_memo_hits
        self._models: dict[tuple[str, int], PredictionMemo | BaseException] = {}
        self._times: dict[int, np.ndarray] = {}
        self.config()  # every starting value is checked now

    # ------------------------------------------------------------------ options
    @property
    def dataset(self) -> str | None:
        return getattr(self.sequence, "dataset", None)

    def config(self, overrides: dict[str, Any] | None = None) -> InitConfig:
        """The resolver: the sequence's dataset profile, the file, base, then overrides."""
        cfg = resolve_config(self.dataset, self._file or None, {**self.base, **(overrides or {})})
        get_method(cfg.method)  # an unregistered method is a ConfigError here
        return cfg

    @staticmethod
    def methods() -> tuple[str, ...]:
        return method_names()

    # ------------------------------------------------------------------ attempt times
    def attempt_times(self, window_s: float | None = None) -> np.ndarray:
        """t_new_ns of every attempt: each camera frame with a full window before it."""
        if window_s is None:
            window_s = self.config().window.window_s
        key = int(round(float(window_s) * 1e9))
        if key not in self._times:
            self._times[key] = attempt_times(self.sequence.frames.t_ns, float(window_s))
        return self._times[key]

    def t_new_at(self, index: int, window_s: float | None = None) -> int:
        """The attempt time of window ``index`` (clipped to the valid range)."""
        ends = self.attempt_times(window_s)
        if len(ends) == 0:
            raise ValueError("the sequence is shorter than one window")
        return int(ends[int(np.clip(index, 0, len(ends) - 1))])

    # ------------------------------------------------------------------ models
    def model(self, config: InitConfig) -> PredictionMemo:
        """The memoized model of config.model / config.seed (built once; raises its error)."""
        got = self._model_or_error(config)
        if isinstance(got, BaseException):
            raise got
        return got

    def _model_or_error(self, config: InitConfig) -> PredictionMemo | BaseException:
        key = (config.model, config.seed)
        if key not in self._models:
            make = self._make_model
            if make is None:
                from ffinit_core.models.factory import make_model as make
            try:
                inner = make(config.model, self.sequence, config.seed, self.cache_dir)
                self._models[key] = PredictionMemo(inner, self.memo_size)
            except Exception as exc:  # noqa: BLE001 - kept: every attempt reports it
                self._models[key] = exc
        return self._models[key]

    # ------------------------------------------------------------------ attempts
    def attempt(
        self,
        t_new_ns: int,
        config: InitConfig | None = None,
        *,
        method: str | None = None,
        observers: Sequence[Any] = (),
        cancel: Any = None,
    ) -> InitResult:
        """One attempt at the camera frame nearest t_new_ns; never raises for a bad attempt
        (a model that cannot be built is an ``error`` failure of the attempts that need it).
        cancel: a methods.base.CancelToken that stops the attempt when set."""
        config = config or self.config()
        if method is not None and method != config.method:
            config = config.replace(method=method)
        model = self._model_or_error(config)
        error = model if isinstance(model, BaseException) else None
        memo = None if error is not None else model
        if memo is not None:
            memo.last = (False, 0.0)
        kw: dict[str, Any] = {"model_error": error} if error is not None else {}
        if cancel is not None:
            kw["cancel"] = cancel
        result = self._initialize(
            self.sequence, int(t_new_ns), config, model=memo, observers=tuple(observers), **kw
        )
        if memo is not None and self.charge_memo_hits:
            _charge_hit(result, memo.last)
        return result

    def compare(
        self,
        t_new_ns: int,
        config: InitConfig | None = None,
        methods: Sequence[str] | None = None,
    ) -> dict[str, InitResult]:
        """Every method (default: all registered) on the same window; the prediction once."""
        config = config or self.config()
        return {m: self.attempt(t_new_ns, config, method=m) for m in (methods or method_names())}


def _charge_hit(result: InitResult, last: tuple[bool, float]) -> None:
    """A reused prediction is charged the time it took to compute (see the session doc)."""
    hit, ms = last
    timing = result.timing_ms
    if not hit or "prediction" not in timing:
        return
    extra = ms - float(timing["prediction"])
    timing["prediction"] = ms
    timing["total"] = float(timing.get("total", 0.0)) + extra


def open_session(
    seq: str | Path, data_root: str | Path | None = None, **kwargs: Any
) -> InitializerSession:
    """A session on ``--seq`` (name or path; see io.catalog), options as in the constructor."""
    return InitializerSession(load_sequence(seq, data_root), **kwargs)
