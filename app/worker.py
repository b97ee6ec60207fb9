"""One worker thread that runs initialization attempts for the UI, latest request first.

viser callbacks run on a thread pool and must stay light: they only ``submit`` a Request.
The worker keeps just the newest pending request (stale ones are dropped and reported), so
dragging a slider never queues a backlog, and runs background steps (the sequence overview)
only while no request waits. ``AttemptRunner`` is what a request runs: one stateless
attempt of the pipeline on one window, reported to the Rerun sink.
"""

from __future__ import annotations

import hashlib
import logging
import threading
import time
import traceback
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ffinit_core.init.config import InitConfig
from ffinit_core.init.records import METHODS, Failure, InitResult

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Request:
    """Run the attempt ending at window ``window_index`` with InitConfig overrides ``params``;
    compare=True also runs every method on the same window."""

    request_id: int
    window_index: int
    params: dict[str, Any]
    compare: bool = False
    submitted: float = field(default_factory=time.perf_counter)


class LatestWorker:
    """Single thread; ``submit`` replaces any request not yet started (latest wins)."""

    def __init__(
        self,
        handle: Callable[[Request], Any],
        *,
        on_dropped: Callable[[Request], None] | None = None,
        on_error: Callable[[Request, BaseException], None] | None = None,
        idle_step: Callable[[], bool] | None = None,
    ):
        self._handle = handle
        self._on_dropped = on_dropped
        self._on_error = on_error
        self.idle_step = idle_step  # returns True while it has more background work
        self._pending: Request | None = None
        self._busy = False
        self._background = idle_step is not None
        self._cv = threading.Condition()
        self._stop = False
        self.ran = 0
        self.dropped = 0
        self._thread = threading.Thread(target=self._loop, name="ffinit-worker", daemon=True)
        self._thread.start()

    def submit(self, request: Request) -> None:
        with self._cv:
            stale, self._pending = self._pending, request
            self._cv.notify_all()
        if stale is not None:
            self.dropped += 1
            if self._on_dropped is not None:
                self._on_dropped(stale)

    def wake(self) -> None:
        """New background work exists (e.g. the overview was restarted)."""
        with self._cv:
            self._background = True
            self._cv.notify_all()

    def _loop(self) -> None:
        while True:
            with self._cv:
                while self._pending is None and not self._stop:
                    if self.idle_step is not None and self._background:
                        break
                    self._cv.wait(timeout=0.2)
                if self._stop:
                    return
                request, self._pending = self._pending, None
                self._busy = True
            try:
                if request is not None:
                    try:
                        self._handle(request)
                    except BaseException as exc:  # the app keeps running whatever happens
                        if self._on_error is not None:
                            self._on_error(request, exc)
                        else:
                            traceback.print_exc()
                    self.ran += 1
                else:
                    try:
                        more = bool(self.idle_step())
                    except BaseException:
                        traceback.print_exc()
                        more = False
                    with self._cv:
                        self._background = more and self._background
            finally:
                with self._cv:
                    self._busy = False
                    self._cv.notify_all()

    def idle(self) -> bool:
        with self._cv:
            return self._pending is None and not self._busy

    def wait_idle(self, timeout: float = 30.0) -> bool:
        """Wait until no request is pending or running (background steps may continue)."""
        deadline = time.monotonic() + timeout
        with self._cv:
            while self._pending is not None or self._busy:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cv.wait(timeout=min(left, 0.05))
        return True

    def stop(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        self._thread.join(timeout=10)


def window_ends(sequence: Any, window_s: float) -> np.ndarray:
    """t_new_ns of every attempt of a sequence: each camera frame with a full window before it."""
    t = np.asarray(sequence.frames.t_ns, dtype=np.int64)
    return t[t >= t[0] + int(round(window_s * 1e9))]


@dataclass
class AttemptOutcome:
    """What one request produced: the attempt's result (or the exception's text)."""

    attempt: int
    window_index: int
    t_new_ns: int
    params: dict[str, Any]
    result: InitResult | None
    error: str | None = None
    compare: dict[str, InitResult] | None = None
    elapsed_ms: float = 0.0
    records: dict[str, Any] = field(default_factory=dict)


class StageRecorder:
    """Observer keeping the last record of every stage (the panel draws from them)."""

    def __init__(self) -> None:
        self.records: dict[str, Any] = {}

    def on_stage(self, stage: str, record: Any) -> None:
        self.records[stage] = record


def error_result(
    sequence: Any, t_new_ns: int, config: InitConfig, exc: BaseException
) -> InitResult:
    """An InitResult of category ``error`` for an attempt that raised."""
    failure = Failure("error", f"error.{type(exc).__name__}", f"{type(exc).__name__}: {exc}")
    t0 = getattr(sequence, "t0_ns", 0)
    return InitResult(
        seq=getattr(sequence, "name", "?"),
        t_new_ns=int(t_new_ns),
        t_new_s=(int(t_new_ns) - int(t0)) / 1e9,
        method=config.method,
        model=config.model,
        success=False,
        failure=failure,
        params=config.to_dict(),
    )


class MemoModel:
    """A model wrapper keeping the last predictions in memory, keyed by keyframe times,
    grid and image bytes: re-running a window with other parameters (K, thresholds, grid,
    method) skips the model, which is what makes a UI change fast. Models are
    deterministic per (name, seed), so a hit returns what a new call would."""

    def __init__(self, make: Callable[[], Any], name: str, size: int = 4):
        self._make = make  # built on first use: a window refused before prediction needs none
        self._inner: Any = None
        self.name = name
        self.size = size
        self.hits = 0
        self._memo: OrderedDict[tuple, Any] = OrderedDict()

    @property
    def inner(self) -> Any:
        if self._inner is None:
            self._inner = self._make()
            self.name = getattr(self._inner, "name", self.name)
        return self._inner

    def key(self) -> str:
        return self.inner.key()

    def predict(self, images: np.ndarray, camera: Any, t_ns: np.ndarray) -> Any:
        digest = hashlib.blake2b(np.ascontiguousarray(images).tobytes(), digest_size=16).digest()
        k = (
            tuple(int(t) for t in t_ns),
            getattr(camera, "width", 0),
            getattr(camera, "height", 0),
            digest,
        )
        if k in self._memo:
            self.hits += 1
            self._memo.move_to_end(k)
            return self._memo[k]
        prediction = self.inner.predict(images, camera, t_ns)
        self._memo[k] = prediction
        while len(self._memo) > self.size:
            self._memo.popitem(last=False)
        return prediction


class AttemptRunner:
    """Runs pipeline attempts on one sequence; models are made once per (name, seed).

    initialize / make_model default to ffinit_core.init.pipeline.initialize and
    ffinit_core.models.factory.make_model; tests may pass stand-ins.
    """

    def __init__(
        self,
        sequence: Any,
        sink: Any = None,
        *,
        base: dict[str, Any] | None = None,
        cache_dir: str | None = None,
        initialize: Callable[..., InitResult] | None = None,
        make_model: Callable[..., Any] | None = None,
        grid: Any = None,
    ):
        self.sequence = sequence
        self.grid = grid  # the model-grid camera (frusta in the viser scene)
        self.sink = sink
        self.base = dict(base or {})
        self.cache_dir = cache_dir
        self._initialize = initialize
        self._make_model = make_model
        self._models: dict[tuple[str, int], Any] = {}
        self._lock = threading.Lock()
        self.attempts = 0

    # ------------------------------------------------------------------ configuration
    def config(self, params: dict[str, Any]) -> InitConfig:
        values = {**self.base, **params}
        dataset = values.pop("dataset", getattr(self.sequence, "dataset", "tumvi"))
        return InitConfig.for_dataset(dataset, **values)

    def windows(self, params: dict[str, Any]) -> np.ndarray:
        return window_ends(self.sequence, self.config(params).window_s)

    def t_new_for(self, window_index: int, params: dict[str, Any]) -> int:
        ends = self.windows(params)
        if len(ends) == 0:
            raise ValueError("the sequence is shorter than one window")
        return int(ends[int(np.clip(window_index, 0, len(ends) - 1))])

    def model(self, config: InitConfig) -> Any:
        key = (config.model, config.seed)
        if key not in self._models:
            make = self._make_model
            if make is None:
                from ffinit_core.models.factory import make_model as make
            self._models[key] = MemoModel(
                lambda: make(config.model, self.sequence, config.seed, self.cache_dir),
                config.model,
            )
        return self._models[key]

    # ------------------------------------------------------------------ attempts
    def run_plain(self, t_new_ns: int, config: InitConfig, observers=()) -> InitResult:
        """One attempt; an exception becomes a result of category ``error``."""
        return self._attempt(t_new_ns, config, observers)[0]

    def _attempt(self, t_new_ns: int, config: InitConfig, observers=()) -> tuple[InitResult, bool]:
        initialize = self._initialize
        if initialize is None:
            from ffinit_core.init.pipeline import initialize
        try:
            model = self.model(config)
            result = initialize(
                self.sequence, int(t_new_ns), config, model=model, observers=tuple(observers)
            )
            return result, False
        except Exception as exc:  # noqa: BLE001 - shown in the panel, the app keeps running
            log.exception("attempt at %d raised", t_new_ns)
            return error_result(self.sequence, t_new_ns, config, exc), True

    def run(
        self, window_index: int, params: dict[str, Any], compare: bool = False
    ) -> AttemptOutcome:
        """The attempt at ``window_index`` reported to the sink (and the other methods when
        comparing); never raises for a bad attempt."""
        start = time.perf_counter()
        with self._lock:
            attempt = self.attempts
            self.attempts += 1
        try:
            config = self.config(params)
            t_new_ns = self.t_new_for(window_index, params)
        except Exception as exc:  # noqa: BLE001 - a bad parameter is shown, not raised
            return AttemptOutcome(attempt, window_index, 0, dict(params), None, f"{exc}")
        full = {**config.to_dict(), "window_index": int(window_index), "t_new_ns": t_new_ns}
        if self.sink is not None:
            self.sink.begin_attempt(attempt, t_new_ns, full)
        recorder = StageRecorder()
        observers = ((self.sink,) if self.sink is not None else ()) + (recorder,)
        result, raised = self._attempt(t_new_ns, config, observers)
        failure = result.failure
        error = failure.message if failure is not None and failure.category == "error" else None
        if raised and self.sink is not None:
            try:  # the pipeline never reported its result
                self.sink.on_stage("result", result)
            except Exception as exc:  # noqa: BLE001 - the sink itself raised: still one attempt
                log.exception("logging the error result of the attempt at %d raised", t_new_ns)
                self.sink.log_exception(exc)
        compared = None
        if compare:
            compared = {config.method: result}
            for method in METHODS:
                if method != config.method:
                    compared[method] = self.run_plain(t_new_ns, config.replace(method=method))
            if self.sink is not None:
                self.sink.log_compare(compared)
        if self.sink is not None:
            self.sink.end_attempt()
        return AttemptOutcome(
            attempt,
            window_index,
            t_new_ns,
            full,
            result,
            error,
            compared,
            (time.perf_counter() - start) * 1e3,
            recorder.records,
        )
