"""One initialization attempt: the window, its preintegration, then the method's stages.

``initialize(sequence, t_new_ns, config)`` selects the window ending at the camera frame
nearest t_new_ns, preintegrates the IMU over its keyframes, and hands both to the registered
method ``config.method`` (``ffinit_core.methods``), which runs its stages on an
``AttemptContext``. Every stage is reported as ``(stage, record)`` to the observers in the
order of ``records.STAGES``; ``result`` always comes last, also on failure. The first refusal
ends the attempt with its Failure; an exception inside a stage becomes
``Failure("error", "error.<ExceptionType>")``, so initialize never raises for data-dependent
problems. Each attempt is a stateless function of its window.

Here the only ``InitResult`` is assembled (a session turns a model that cannot even be built
into a failed attempt through this same function).
"""

from __future__ import annotations

import logging
import time
from collections import OrderedDict
from typing import Any

import numpy as np

from ffinit_core.camera import model_grid_for
from ffinit_core.errors import ConfigError
from ffinit_core.imu import preintegrate_window
from ffinit_core.init import metrics, window
from ffinit_core.init.records import Failure, InitResult
from ffinit_core.methods import AttemptContext, Stop, get_method
from ffinit_core.methods.base import notify
from ffinit_core.options import InitConfig
from ffinit_core.types import NS_PER_S

log = logging.getLogger(__name__)


def _bias(sequence: Any, win: Any, config: InitConfig) -> tuple[np.ndarray, np.ndarray]:
    """Linearization point of the preintegration: zero (paper) or the true biases."""
    if config.bias == "zero":
        return np.zeros(3), np.zeros(3)
    biases = sequence.gt.biases(int(win.t_ns[0])) if sequence.gt is not None else None
    if biases is None:
        raise ConfigError("bias", "truth", "a sequence whose ground truth has IMU biases")
    return tuple(np.asarray(b, float).reshape(3) for b in biases)


def initialize(
    sequence: Any,
    t_new_ns: int,
    config: InitConfig,
    model: Any = None,
    observers: Any = (),
    model_error: BaseException | None = None,
    windows: WindowMemo | None = None,
) -> InitResult:
    """One attempt ending at the camera frame nearest t_new_ns (see module doc).

    model: the point-map model (None: made from config.model when the method needs it).
    model_error: the model could not be built (the session passes it): the attempt fails
    with it as an ``error`` once it reaches the prediction, like any other exception.
    windows: a WindowMemo shared by attempts on the same sequence (the session's).
    """
    t_all = time.perf_counter()
    t_new_ns = int(t_new_ns)
    frames = getattr(sequence, "frames", None)
    t0_seq = int(frames.t_ns[0]) if frames is not None and len(frames) else t_new_ns
    result = InitResult(
        seq=str(getattr(sequence, "name", "")),
        t_new_ns=t_new_ns,
        t_new_s=(t_new_ns - t0_seq) / NS_PER_S,
        method=config.method,
        model=str(getattr(model, "name", None) or config.model),
        success=False,
        failure=None,
        params=config.to_dict(),
    )
    ctx: AttemptContext | None = None
    t_stage: dict[str, float] = {}
    try:
        method = get_method(config.method)
        ctx = _prepare(sequence, t_new_ns, config, model, observers, result, t_stage, windows)
        if model_error is not None and method.uses_prediction:
            raise model_error
        method.run(ctx)
        result.success = True
    except Stop as stop:
        result.failure = stop.failure
    except Exception as exc:  # noqa: BLE001 - data-dependent problems become failures
        log.debug("attempt at %d failed with an exception", t_new_ns, exc_info=True)
        result.failure = Failure("error", f"error.{type(exc).__name__}", str(exc) or repr(exc))
    if result.window is not None:
        result.t_new_ns = int(result.window.t_new_ns)
        result.t_new_s = (result.t_new_ns - t0_seq) / NS_PER_S
    try:
        result.errors = metrics.errors_for(result.truth, result.linear, result.refined)
    except Exception:  # noqa: BLE001
        log.exception("scoring failed")
    result.timing_ms = {k: float(v) for k, v in t_stage.items()}
    result.timing_ms["total"] = 1e3 * (time.perf_counter() - t_all)
    notify(tuple(observers or ()), "result", result)
    return result


def _prepare(
    sequence, t_new_ns, config, model, observers, result, t_stage, windows=None
) -> AttemptContext:
    """Window and preintegration: what every method starts from (refusals raise Stop)."""
    observers = tuple(observers or ())
    key = WindowMemo.key(t_new_ns, config)
    t0 = time.perf_counter()
    got = windows.get(key) if windows is not None else None
    if got is None:
        try:
            win, preint = _window_stage(sequence, t_new_ns, config)
        finally:
            ms = 1e3 * (time.perf_counter() - t0)
        truth = None if isinstance(win, Failure) else metrics.window_truth(sequence, win, None)
        got = (win, preint, truth, ms)
        if windows is not None:
            windows.put(key, got)
    win, preint, truth, ms = got
    if windows is None or windows.charge_hits:
        t_stage["window"] = ms
    else:  # the lookup (or the computation just made)
        t_stage["window"] = min(ms, 1e3 * (time.perf_counter() - t0))
    if isinstance(win, Failure):
        raise Stop(win)
    result.window = win
    notify(observers, "window", win)
    ctx = AttemptContext(
        sequence, config, win, preint, sequence.calib, model_grid_for(sequence), result,
        observers, model, t_stage,
    )  # fmt: skip
    ctx.report("preintegration", preint)
    result.truth = truth
    return ctx


def _window_stage(sequence, t_new_ns, config) -> tuple[Any, Any]:
    """(window or the Failure refusing it, its preintegration): the timed window stage."""
    win = window.select_window(sequence, t_new_ns, config, load_images="lazy")
    if isinstance(win, Failure):
        return win, None
    b_g, b_a = _bias(sequence, win, config)
    args = (sequence.imu, win.t_ns, b_g, b_a, sequence.calib.imu_noise, config.gravity)
    return win, preintegrate_window(*args)


class WindowMemo:
    """The last windows of a sequence with their preintegration and truth, for attempts of
    several methods (a compare, an evaluation segment) or parameter sets on one window:
    the window stage runs once per window. The records are shared (read-only by contract;
    the keyframe images, loaded on first use, then serve every method).

    Keyed by the attempt time and the options the window stage reads; ``charge_hits``: a
    hit is charged the window stage's time when it was computed (each method's runtime as
    if it ran alone, as session.PredictionMemo does for the prediction).
    """

    def __init__(self, size: int = 4, charge_hits: bool = False):
        self.size, self.charge_hits = int(size), bool(charge_hits)
        self.hits = 0
        self._memo: OrderedDict[tuple, tuple] = OrderedDict()

    @staticmethod
    def key(t_new_ns: int, config: InitConfig) -> tuple:
        w, a = config.window, config.accept
        return (int(t_new_ns), float(w.window_s), int(w.keyframes), float(a.max_imu_gap_s),
                float(a.min_rotation_deg), str(config.bias), float(config.gravity))  # fmt: skip

    def get(self, key: tuple) -> tuple | None:
        got = self._memo.get(key)
        if got is not None:
            self.hits += 1
            self._memo.move_to_end(key)
        return got

    def put(self, key: tuple, value: tuple) -> None:
        self._memo[key] = value
        while len(self._memo) > self.size:
            self._memo.popitem(last=False)
