"""One initialization attempt: the stages in order, each reported to the observers.

``initialize(sequence, t_new_ns, config)`` runs window -> preintegration -> prediction ->
samples -> linear system -> RANSAC -> linear solution -> (tracks) -> regions -> refinement ->
covariance -> result, reporting ``(stage, record)`` to every observer in the order of
``records.STAGES`` (``result`` always last, also on failure). The first refusal ends the
attempt with its Failure; an exception inside a stage becomes ``Failure("error",
"error.<ExceptionType>")``, so initialize never raises for data-dependent problems. An
observer that raises is logged and skipped: watching must not change the attempt.

Each attempt is a stateless function of its window: nothing carries over between calls.
The refinement modules (init.refine_ff, init.refine_sc, baselines.dongsi, ...) are imported
on first use; one that cannot be imported is an ``error.ModuleNotFoundError`` failure (it
used to end the attempt early as a "success" without refinement).
"""

from __future__ import annotations

import importlib
import logging
import time
from typing import Any

import numpy as np

from ffinit_core.init.records import Failure, InitResult
from ffinit_core.types import NS_PER_S

log = logging.getLogger(__name__)

#: timing_ms keys of the --json contract (always present there; null when not run).
TIMING_KEYS = (
    "window",
    "prediction",
    "sampling",
    "linear",
    "ransac",
    "refine",
    "covariance",
    "total",
)


class _Stop(Exception):
    """Internal: a stage refused (carries the Failure)."""

    def __init__(self, failure: Failure):
        self.failure = failure


def _stage_fn(module: str, attr: str):
    """module.attr, imported on first use (gtsam, cv2 load only when a stage needs them)."""
    return getattr(importlib.import_module(module), attr)


class _Attempt:
    """Book-keeping of one attempt: observers, timings, the result being filled."""

    def __init__(self, observers, result: InitResult):
        self.observers = tuple(observers or ())
        self.result = result
        self.t_stage: dict[str, float] = {}

    def report(self, stage: str, record: Any) -> None:
        for obs in self.observers:
            try:
                obs.on_stage(stage, record)
            except Exception:  # noqa: BLE001 - an observer must never break the attempt
                log.exception("observer %r failed on stage %s", obs, stage)

    def timed(self, key: str, fn, *args):
        t0 = time.perf_counter()
        try:
            return fn(*args)
        finally:
            self.t_stage[key] = self.t_stage.get(key, 0.0) + 1e3 * (time.perf_counter() - t0)

    @staticmethod
    def check(value):
        if isinstance(value, Failure):
            raise _Stop(value)
        return value


def _bias(sequence, window, config) -> tuple[np.ndarray, np.ndarray]:
    """Linearization point of the preintegration: zero (paper) or the true biases."""
    if config.bias == "zero":
        return np.zeros(3), np.zeros(3)
    from ffinit_core.errors import ConfigError

    biases = sequence.gt.biases(int(window.t_ns[0])) if sequence.gt is not None else None
    if biases is None:
        raise ConfigError("bias", "truth", "a sequence whose ground truth has IMU biases")
    return tuple(np.asarray(b, float).reshape(3) for b in biases)


def initialize(
    sequence,
    t_new_ns: int,
    config,
    model=None,
    observers=(),
) -> InitResult:
    """One attempt ending at the camera frame nearest t_new_ns (see module doc)."""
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
    att = _Attempt(observers, result)
    try:
        _run(sequence, t_new_ns, config, model, att)
        result.success = True
    except _Stop as stop:
        result.failure = stop.failure
    except Exception as exc:  # noqa: BLE001 - data-dependent problems become failures
        log.debug("attempt at %d failed with an exception", t_new_ns, exc_info=True)
        result.failure = Failure("error", f"error.{type(exc).__name__}", str(exc) or repr(exc))
    if result.window is not None:
        result.t_new_ns = int(result.window.t_new_ns)
        result.t_new_s = (result.t_new_ns - t0_seq) / NS_PER_S
    try:
        from ffinit_core.init.metrics import errors_for

        result.errors = errors_for(result.truth, result.linear, result.refined)
    except Exception:  # noqa: BLE001
        log.exception("scoring failed")
    result.timing_ms = {k: float(v) for k, v in att.t_stage.items()}
    result.timing_ms["total"] = 1e3 * (time.perf_counter() - t_all)
    att.report("result", result)
    return result


def _run(sequence, t_new_ns: int, config, model, att: _Attempt) -> None:
    from ffinit_core import imu as imu_mod
    from ffinit_core.camera import model_grid_for
    from ffinit_core.init import acceptance, linear, metrics, ransac, sampling, window

    res = att.result
    calib = sequence.calib
    # --- window ------------------------------------------------------------------------
    win = att.check(att.timed("window", window.select_window, sequence, t_new_ns, config))
    res.window = win
    att.report("window", win)
    camera = model_grid_for(sequence)
    # --- preintegration (timed with the window: both are data preparation) ---------------
    b_g, b_a = _bias(sequence, win, config)
    preint = att.timed(
        "window",
        imu_mod.preintegrate_window,
        sequence.imu,
        win.t_ns,
        b_g,
        b_a,
        calib.imu_noise,
        config.gravity,
    )
    att.report("preintegration", preint)
    if config.method == "dongsi":
        _run_dongsi(sequence, config, att, win, preint, calib, camera)
        return
    # --- prediction --------------------------------------------------------------------
    if model is None:
        from ffinit_core.models.factory import make_model

        model = make_model(config.model, sequence, seed=config.seed)
        res.model = str(model.name)
    pred = att.timed("prediction", model.predict, win.images, camera, win.t_ns)
    _check_prediction(pred, len(win.t_ns), camera)
    att.report("prediction", pred)
    res.truth = metrics.window_truth(sequence, win, pred)
    # --- samples -----------------------------------------------------------------------
    samples = att.check(att.timed("sampling", sampling.sample_points, pred, camera, config))
    att.report("samples", samples)
    # --- linear system -----------------------------------------------------------------
    system = att.timed("linear", linear.build_linear_system, samples, preint, calib, config)
    res.linear_info = {
        "num_samples": len(samples),
        "singular_values": system.singular_values.tolist(),
        "sv_block": system.sv_block.tolist(),
        "cond": system.cond,
        "cond_block": system.cond_block,
        "rank": system.rank,
        "inlier_ratio": None,
    }
    att.report("linear_system", system)
    att.check(linear.check_rank(system, config))
    # --- RANSAC ------------------------------------------------------------------------
    mask = None
    if config.ransac:
        rr = att.check(att.timed("ransac", ransac.run_ransac, system, samples, config))
        mask = rr.inlier_mask
        res.linear_info["inlier_ratio"] = rr.inlier_ratio
        res.linear_info["ransac_iterations"] = rr.iterations
        att.report("ransac", rr)
        att.check(linear.check_rank(system, config, mask))
    else:
        res.linear_info["inlier_ratio"] = 1.0
    # --- linear solution and its acceptance --------------------------------------------
    x = att.timed("linear", linear.solve_system, system, mask, config.gravity)
    mean_res = linear.mean_weighted_residual(system, x, mask)
    sol = linear.linear_solution(x, preint, mean_res)
    res.linear = sol
    res.linear_info["mean_residual"] = mean_res
    att.report("linear_solution", sol)
    att.check(acceptance.check_linear(sol, system, mask, config))
    inliers = samples if mask is None else samples.subset(mask)
    # --- refinement (lazily: modules of the refinement engineer) -----------------------
    _refine(sequence, config, att, win, preint, inliers, sol, pred, calib, camera)


def _check_prediction(pred, n_keyframes: int, camera) -> None:
    """A model must answer one map per keyframe on the model grid: anything else would be
    sampled with the wrong pixel rays (or index past the keyframes) without an error."""
    want = (n_keyframes, camera.height, camera.width)
    pts, conf = np.shape(pred.points_C0), np.shape(pred.conf)
    if pts != (*want, 3) or conf != want:
        raise ValueError(
            f"model {getattr(pred, 'model', '?')} returned points_C0 {pts} and conf {conf}; "
            f"the window and model grid {getattr(camera, 'name', '')} need {(*want, 3)} and {want}"
        )


def _run_dongsi(sequence, config, att, win, preint, calib, camera) -> None:
    """Dong-Si baseline: KLT tracks instead of a point map (no model, no samples).

    Its closed-form solution is reported as the linear stage; the KLT time counts as
    "sampling" (the observation-extraction stage of the timing contract).
    """
    from ffinit_core.init import metrics

    res = att.result
    res.model = "none"
    res.truth = metrics.window_truth(sequence, win, None)
    track_klt = _stage_fn("ffinit_core.features.klt", "track_klt")
    solve = _stage_fn("ffinit_core.baselines.dongsi", "solve_dongsi")
    refine = _stage_fn("ffinit_core.baselines.dongsi", "refine_dongsi")
    tracks = att.timed("sampling", track_klt, win.images, config)
    out = att.check(att.timed("linear", solve, win, preint, tracks, config, calib, camera))
    sol, info = out if isinstance(out, tuple) else (out, {})
    res.linear = sol
    res.linear_info = {
        "num_samples": int(tracks.num_tracks),
        "inlier_ratio": None,
        "singular_values": [float(v) for v in (info or {}).get("singular_values", [])],
        "dongsi": info,
    }
    att.report("linear_solution", sol)
    att.report("tracks", tracks)
    refined = att.check(
        att.timed("refine", refine, win, preint, tracks, sol, config, calib, camera)
    )
    _finish_refined(config, att, refined)


def _refine(sequence, config, att, win, preint, inliers, sol, pred, calib, camera) -> None:
    method = config.method
    tracks = None
    if method == "sc":
        track_klt = _stage_fn("ffinit_core.features.klt", "track_klt")
        tracks = att.timed("refine", track_klt, win.images, config)
        att.report("tracks", tracks)
    compute_regions = _stage_fn("ffinit_core.init.regions", "compute_regions")
    if method == "ff":
        refine = _stage_fn("ffinit_core.init.refine_ff", "refine_ff")
    else:
        refine = _stage_fn("ffinit_core.init.refine_sc", "refine_sc")
    regions = att.timed("refine", compute_regions, inliers.points_C0, config.grid_n)
    att.report("regions", regions)
    if method == "ff":
        args = (win, preint, inliers, sol, regions, config, calib, camera)
    else:
        args = (win, preint, inliers, sol, regions, tracks, pred, config, calib, camera)
    refined = att.check(att.timed("refine", refine, *args))
    _finish_refined(config, att, refined)


def _finish_refined(config, att, refined) -> None:
    """Report the refined solution, run the nl checks, then the covariance stage."""
    res = att.result
    res.refined = refined
    att.report("refined", refined)
    check_refined = _stage_fn("ffinit_core.init.refine_checks", "check_refined")
    att.check(check_refined(refined, config))
    newest_covariance = _stage_fn("ffinit_core.init.covariance", "newest_covariance")
    cov = att.check(att.timed("covariance", newest_covariance, refined, config))
    res.covariance = cov
    att.report("covariance", cov)


# ----------------------------------------------------------------------------------------
# the ffinit-run --json contract


def _vec(v) -> list[float] | None:
    return None if v is None else [float(a) for a in np.asarray(v, float).ravel()]


def _num(v) -> float | None:
    if v is None:
        return None
    v = float(v)
    return v if np.isfinite(v) else None


def result_to_json(result: InitResult) -> dict:
    """The ffinit-run --json object (issue 3 contract, refined filled when present)."""
    lin = None
    if result.linear is not None:
        info = result.linear_info or {}
        lin = {
            "scale": _num(result.linear.scale),
            "velocity_I0": _vec(result.linear.v_I0),
            "gravity_I0": _vec(result.linear.g_I0),
            "inlier_ratio": _num(info.get("inlier_ratio")),
            "num_samples": int(info.get("num_samples", 0)),
            "singular_values": [float(s) for s in info.get("singular_values", [])],
        }
    ref = None
    if result.refined is not None:
        r = result.refined
        ref = {
            "scale": _num(r.scale),
            "scales": _vec(r.scales),
            "velocity_I0": _vec(r.v_I0),
            "gravity_I0": _vec(r.g_I0),
            "iterations": int(r.iterations),
            "converged": bool(r.converged),
            "mean_residual_px": _num(r.mean_residual_px),
            "covariance_diag": _vec(result.covariance.diag) if result.covariance else None,
        }
    truth = None
    if result.truth is not None:
        truth = {
            "scale": _num(result.truth.scale),
            "velocity_I0": _vec(result.truth.v_I0),
            "gravity_I0": _vec(result.truth.g_I0),
        }
    from ffinit_core.init.metrics import ERROR_KEYS

    errors = {k: _num((result.errors or {}).get(k)) for k in ERROR_KEYS}
    timing = {k: _num((result.timing_ms or {}).get(k)) for k in TIMING_KEYS}
    return {
        "seq": result.seq,
        "t_new": float(result.t_new_s),
        "method": result.method,
        "model": result.model,
        "success": bool(result.success),
        "failure": result.failure.to_dict() if result.failure is not None else None,
        "linear": lin,
        "refined": ref,
        "truth": truth,
        "errors": errors,
        "timing_ms": timing,
    }
