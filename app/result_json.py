"""The ``ffinit-run --json`` contract: one attempt's result as a JSON object.

Keys: seq, t_new, method, model, success, failure (category, reason, message, measured,
threshold), checks (every acceptance check in pipeline order: name, category, status pass /
fail / not reached / skipped, passed, measured, threshold, margin = measured - threshold,
direction of a pass, option holding the threshold, unit, note), linear, refined, truth,
errors (ERROR_KEYS), timing_ms (TIMING_KEYS, null when a stage did not run). The
evaluation's rows and the panel's status read the same fields.
"""

from __future__ import annotations

import numpy as np

from ffinit_core.init.metrics import ERROR_KEYS
from ffinit_core.init.records import InitResult
from ffinit_core.types import finite_or_none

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


def _vec(v) -> list[float] | None:
    return None if v is None else [float(a) for a in np.asarray(v, float).ravel()]


def result_to_json(result: InitResult) -> dict:
    """The ffinit-run --json object (issue 3 contract, refined filled when present)."""
    lin = None
    if result.linear is not None:
        info = result.linear_info or {}
        lin = {
            "scale": finite_or_none(result.linear.scale),
            "velocity_I0": _vec(result.linear.v_I0),
            "gravity_I0": _vec(result.linear.g_I0),
            "inlier_ratio": finite_or_none(info.get("inlier_ratio")),
            "num_samples": int(info.get("num_samples", 0)),
            "singular_values": [float(s) for s in info.get("singular_values", [])],
        }
    ref = None
    if result.refined is not None:
        r = result.refined
        ref = {
            "scale": finite_or_none(r.scale),
            "scales": _vec(r.scales),
            "velocity_I0": _vec(r.v_I0),
            "gravity_I0": _vec(r.g_I0),
            "iterations": int(r.iterations),
            "converged": bool(r.converged),
            "mean_residual_px": finite_or_none(r.mean_residual_px),
            "covariance_diag": _vec(result.covariance.diag) if result.covariance else None,
        }
    truth = None
    if result.truth is not None:
        truth = {
            "scale": finite_or_none(result.truth.scale),
            "velocity_I0": _vec(result.truth.v_I0),
            "gravity_I0": _vec(result.truth.g_I0),
        }
    errors = {k: finite_or_none((result.errors or {}).get(k)) for k in ERROR_KEYS}
    timing = {k: finite_or_none((result.timing_ms or {}).get(k)) for k in TIMING_KEYS}
    return {
        "seq": result.seq,
        "t_new": float(result.t_new_s),
        "method": result.method,
        "model": result.model,
        "success": bool(result.success),
        "failure": result.failure.to_dict() if result.failure is not None else None,
        "checks": [c.to_dict() for c in result.checks],
        "linear": lin,
        "refined": ref,
        "truth": truth,
        "errors": errors,
        "timing_ms": timing,
    }
