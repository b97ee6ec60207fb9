"""The interface of an initialization method and the typed context it runs in.

A method is a ``Method`` (name as users type it, label for tables, and ``run(ctx)``), defined
in one module of this package and listed once in ``methods/__init__.py``. ``run`` gets an
``AttemptContext`` holding what the pipeline has prepared (the window, its preintegration,
the calibration, the model-grid camera, the options) and the ways to reach the rest: the
model's prediction and the KLT tracks (computed on first use, timed and reported), stage
reporting (``report``), timing (``timed``) and refusal (``check``: a ``Failure`` stops the
attempt and is recorded as its failed check). A method fills ``ctx.result`` (linear, refined,
covariance, linear_info) as it goes, and declares its acceptance checks in pipeline order
(``Method.checks``, names of ``init.checks.CHECKS``) so the checks it never reached are shown.

Cancellation is cooperative: ``ctx.cancel`` (a ``CancelToken`` another thread may set) is
looked at before every timed stage and, through ``ctx.iteration_hook``, inside the RANSAC and
refinement loops; a set token ends the attempt with the category ``cancelled``.
OpenVINS's ``InertialInitializer`` choosing a strategy is the model.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ffinit_core.features.klt import Tracks, track_klt
from ffinit_core.init import checks, metrics
from ffinit_core.init.records import Failure, InitResult, Window
from ffinit_core.models.base import Prediction
from ffinit_core.options import InitConfig
from ffinit_core.types import Calibration, Preintegration

log = logging.getLogger(__name__)


def notify(observers: Sequence[Any], stage: str, record: Any) -> None:
    """Hand a stage record to every observer (one that raises is logged and skipped)."""
    for obs in observers:
        try:
            obs.on_stage(stage, record)
        except Exception:  # noqa: BLE001 - watching must not change the attempt
            log.exception("observer %r failed on stage %s", obs, stage)


class Stop(Exception):
    """A stage refused: carries the Failure that ends the attempt."""

    def __init__(self, failure: Failure):
        super().__init__(failure.reason)
        self.failure = failure


class CancelToken:
    """Asks a running attempt to stop (set from any thread: the panel's Cancel button, a
    restarted overview) and shows where it is: ``stage`` is the timed stage it last entered
    (the UI's "running · stage" indicator). Checked between stages and in the loops."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self.reason = "cancelled"
        self.stage = ""

    def cancel(self, reason: str = "cancelled by the user") -> None:
        self.reason = reason
        self._event.set()

    @property
    def cancelled(self) -> bool:
        return self._event.is_set()


class Cancelled(Stop):
    """The attempt stopped because its token was set: Failure("cancelled", "cancelled", ...)
    naming the stage it was in and how long it had run."""

    def __init__(self, token: CancelToken, stage: str, elapsed_ms: float):
        super().__init__(
            Failure(
                "cancelled",
                "cancelled",
                f"{token.reason} during {stage or 'the start'} after {elapsed_ms:.0f} ms",
            )
        )


def _checkpoint(token: CancelToken | None, started: float, stage: str) -> None:
    """Mark ``stage`` on the token and raise Cancelled when it is set."""
    if token is None:
        return
    token.stage = stage
    if token.cancelled:
        raise Cancelled(token, stage, 1e3 * (time.perf_counter() - started))


@dataclass(frozen=True)
class Method:
    """A registered initialization method.

    name: what users type (``--method``, ``--methods``); label: how tables name it;
    run(ctx): the method's stages after the window and the preintegration;
    uses_prediction / uses_tracks: which inputs it reads (the UI and the docs say so);
    checks: its acceptance checks in pipeline order after the window's (names of
    ``init.checks.CHECKS``; a method may leave it empty: its failing check is still
    recorded, only the "not reached" ones are not listed).
    """

    name: str
    label: str
    run: Callable[[AttemptContext], None]
    uses_prediction: bool
    uses_tracks: bool
    doc: str = ""
    checks: tuple[str, ...] = ()


@dataclass
class AttemptContext:
    """What one attempt's method works on (frames as in records.py)."""

    sequence: Any
    config: InitConfig
    window: Window
    preint: Preintegration
    calib: Calibration
    camera: Any  # the model-grid PinholeGrid
    result: InitResult
    observers: Sequence[Any] = ()
    model: Any = None  # a PointMapModel, or None: made from config.model on first use
    t_stage: dict[str, float] = field(default_factory=dict)
    cancel: CancelToken | None = None
    started: float = field(default_factory=time.perf_counter)
    _prediction: Prediction | None = None
    _tracks: Tracks | None = None

    # ------------------------------------------------------------------ book-keeping
    def report(self, stage: str, record: Any) -> None:
        notify(self.observers, stage, record)

    def checkpoint(self, stage: str) -> None:
        """Enter ``stage``: stop here (Cancelled) when the token is set."""
        _checkpoint(self.cancel, self.started, stage)

    def timed(self, key: str, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        """fn(*args, **kwargs) after a cancellation checkpoint, its wall time added to
        timing_ms[key]."""
        self.checkpoint(key)
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            self.t_stage[key] = self.t_stage.get(key, 0.0) + 1e3 * (time.perf_counter() - t0)

    @staticmethod
    def check(value: Any) -> Any:
        """value, unless it is a Failure: then the attempt stops with it (recorded as the
        attempt's failed check when the stage did not record it through ``checks.gate``)."""
        if isinstance(value, Failure):
            checks.record_failure(value)
            raise Stop(value)
        return value

    def iteration_hook(self, trace: str) -> Callable[[int, float], None]:
        """A callback for a stage's loop: appends (iteration, value) to result.traces[trace]
        (RANSAC: hypotheses and best inlier ratio; refinement: iteration and cost) and stops
        the attempt there when cancelled."""
        rows = self.result.traces.setdefault(trace, [])
        # The hook must not hold the context: gtsam keeps it in its C++ parameters, a cycle
        # the garbage collector cannot see, which kept every attempt's prediction alive
        # (17 MB per attempt in tests/test_app_soak.py).
        token, started = self.cancel, self.started

        def hook(iteration: int, value: float) -> None:
            rows.append((int(iteration), float(value)))
            _checkpoint(token, started, trace)

        return hook

    # ------------------------------------------------------------------ inputs on demand
    def prediction(self) -> Prediction:
        """The model's point maps of the keyframes (computed once, timed, reported)."""
        if self._prediction is None:
            if self.model is None:
                from ffinit_core.models.factory import make_model

                self.model = make_model(self.config.model, self.sequence, seed=self.config.seed)
                self.result.model = str(self.model.name)
            pred = self.timed(
                "prediction", self.model.predict, self.window.images, self.camera, self.window.t_ns
            )
            check_prediction(pred, len(self.window.t_ns), self.camera)
            self._prediction = pred
            self.report("prediction", pred)
            self.result.truth = metrics.window_truth(self.sequence, self.window, pred)
        return self._prediction

    def tracks(self, timing_key: str) -> Tracks:
        """KLT tracks over the keyframe images (computed once; time charged to timing_key)."""
        if self._tracks is None:
            self._tracks = self.timed(timing_key, track_klt, self.window.images, self.config.klt)
            self.report("tracks", self._tracks)
        return self._tracks


def check_prediction(pred: Prediction, n_keyframes: int, camera: Any) -> None:
    """A model must answer one map per keyframe on the model grid: anything else would be
    sampled with the wrong pixel rays (or index past the keyframes) without an error."""
    want = (n_keyframes, camera.height, camera.width)
    pts, conf = np.shape(pred.points_C0), np.shape(pred.conf)
    if pts != (*want, 3) or conf != want:
        raise ValueError(
            f"model {getattr(pred, 'model', '?')} returned points_C0 {pts} and conf {conf}; "
            f"the window and model grid {getattr(camera, 'name', '')} need {(*want, 3)} and {want}"
        )
