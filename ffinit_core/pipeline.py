"""One initialization attempt: the window, its preintegration, then the method's stages.

``initialize(sequence, t_new_ns, config)`` selects the window ending at the camera frame
nearest t_new_ns, preintegrates the IMU over its keyframes, and hands both to the registered
method ``config.method`` (``ffinit_core.methods``), which runs its stages on an
``AttemptContext``. Every stage is reported as ``(stage, record)`` to the observers in the
order of ``records.STAGES``; ``result`` always comes last, also on failure. The first refusal
ends the attempt with its Failure; an exception inside a stage becomes
``Failure("error", "error.<ExceptionType>")``, so initialize never raises for data-dependent
problems. Each attempt is a stateless function of its window.

Every acceptance check evaluated is recorded (``init.checks``) into ``result.checks`` with
its measured value, in pipeline order, followed by the declared checks never reached. The
window's IMU signal (``result.excitation``) and truth are computed right after its frames are
chosen, also when its gates refuse it (the evidence of an obs failure). ``cancel``: a
``CancelToken``; once set, the attempt ends at the next checkpoint as ``cancelled``.

Here the only ``InitResult`` is assembled (a session turns a model that cannot even be built
into a failed attempt through this same function).
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from ffinit_core.camera import model_grid_for
from ffinit_core.errors import ConfigError, DataError
from ffinit_core.imu import preintegrate_window
from ffinit_core.init import checks, metrics, window
from ffinit_core.init.records import Failure, InitResult, Window
from ffinit_core.methods import AttemptContext, Stop, get_method
from ffinit_core.methods.base import CancelToken, notify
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
    cancel: CancelToken | None = None,
) -> InitResult:
    """One attempt ending at the camera frame nearest t_new_ns (see module doc).

    model: the point-map model (None: made from config.model when the method needs it).
    model_error: the model could not be built (the session passes it): the attempt fails
    with it as an ``error`` once it reaches the prediction, like any other exception.
    cancel: set from another thread to stop the attempt at its next checkpoint.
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
    t_stage: dict[str, float] = {}
    log_checks = checks.CheckLog()
    order = checks.WINDOW_CHECKS
    try:
        with checks.recording(log_checks):
            method = get_method(config.method)
            order = checks.WINDOW_CHECKS + tuple(method.checks)
            ctx = _prepare(sequence, t_new_ns, config, model, observers, result, t_stage, cancel)
            if model_error is not None and method.uses_prediction:
                raise model_error
            method.run(ctx)
        result.success = True
    except Stop as stop:
        result.failure = stop.failure
        if stop.failure.category != "cancelled":  # a refusal the stage did not gate itself
            log_checks.add_failure(stop.failure)
    except Exception as exc:  # noqa: BLE001 - data-dependent problems become failures
        log.debug("attempt at %d failed with an exception", t_new_ns, exc_info=True)
        result.failure = Failure("error", f"error.{type(exc).__name__}", str(exc) or repr(exc))
    result.checks = log_checks.close(order, failed=not result.success)
    end = result.window or result.excitation
    if end is not None:
        result.t_new_ns = int(end.t_new_ns)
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
    sequence, t_new_ns, config, model, observers, result, t_stage, cancel
) -> AttemptContext:
    """Window and preintegration: what every method starts from (refusals raise Stop)."""
    observers = tuple(observers or ())
    t0 = time.perf_counter()
    if cancel is not None and cancel.cancelled:
        from ffinit_core.methods.base import Cancelled

        raise Cancelled(cancel, "window", 0.0)
    try:
        win = window.keyframe_window(sequence, t_new_ns, config)
        _window_evidence(sequence, t_new_ns, config, win, result)
        fail = window.accept_window(sequence, win, config) if isinstance(win, Window) else win
    finally:
        t_stage["window"] = 1e3 * (time.perf_counter() - t0)
    if fail is not None:
        raise Stop(fail)
    result.window = win
    notify(observers, "window", win)
    camera = model_grid_for(sequence)
    calib = sequence.calib
    ctx = AttemptContext(
        sequence, config, win, None, calib, camera, result, observers, model,
        t_stage, cancel,
    )  # fmt: skip
    b_g, b_a = _bias(sequence, win, config)
    args = (sequence.imu, win.t_ns, b_g, b_a, calib.imu_noise, config.gravity)
    ctx.preint = ctx.timed("window", preintegrate_window, *args)  # data preparation too
    ctx.report("preintegration", ctx.preint)
    return ctx


def _window_evidence(sequence, t_new_ns, config, win, result) -> None:
    """The window's IMU signal and truth (result.excitation, result.truth), computed before
    its gates so that a refused window shows what they measured. A window the IMU does not
    cover has no signal."""
    frames = getattr(sequence, "frames", None)
    if frames is None or len(frames) == 0:
        return
    if isinstance(win, Window):
        t_start, t_new = win.t_start_ns, win.t_new_ns
    else:
        t_start, t_new = window.window_span(frames, t_new_ns, config.window.window_s)
    try:
        result.excitation = window.excitation(sequence, t_start, t_new, _as_window(win))
    except DataError:
        result.excitation = None
    if isinstance(win, Window):
        result.truth = metrics.window_truth(sequence, win, None)


def _as_window(win: Any) -> Window | None:
    return win if isinstance(win, Window) else None
