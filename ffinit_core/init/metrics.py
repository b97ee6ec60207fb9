"""Scoring an attempt against ground truth (DESIGN §7): gravity, velocity, scale errors.

Gravity error: angle between the estimated and the true g_I0 (body frame of the oldest
keyframe); velocity error: |v_I0 - v_I0_true| in the same frame; scale error: relative to the
emulator's recorded true scale (metric = scale * predicted), in %.
"""

from __future__ import annotations

import numpy as np

from ffinit_core.init.records import Truth
from ffinit_core.types import GRAVITY

#: Samples per second of the true path over the window (Truth.path_G).
PATH_RATE_HZ = 100.0


def window_truth(sequence, window, prediction=None) -> Truth | None:
    """Truth of the window from the sequence's ground truth, or None without one; its path
    (positions from the first keyframe to t_new at PATH_RATE_HZ) relative to I0."""
    gt = getattr(sequence, "gt", None)
    if gt is None or window is None or not gt.contains(window.t_ns):
        return None
    t = np.asarray(window.t_ns, dtype=np.int64)
    R_G_I = gt.rotation(t).as_matrix()
    p_G_I = gt.position(t)
    v_G = gt.velocity(t[0])
    R_I0_G = R_G_I[0].T
    scale = None
    if prediction is not None and prediction.meta.get("true_scale") is not None:
        scale = float(prediction.meta["true_scale"])
    n_path = max(2, int(round((t[-1] - t[0]) * 1e-9 * PATH_RATE_HZ)) + 1)
    path_t = np.linspace(t[0], t[-1], n_path).round().astype(np.int64)
    b_g = b_a = None
    biases = gt.biases(int(window.t_new_ns))
    if biases is not None:
        b_g, b_a = (np.asarray(b, float).reshape(3) for b in biases)
    return Truth(
        scale=scale,
        v_I0=R_I0_G @ np.asarray(v_G, float).reshape(3),
        g_I0=R_I0_G @ np.array([0.0, 0.0, GRAVITY]),
        R_G_Ii=R_G_I,
        p_G_Ii=p_G_I - p_G_I[0],
        b_g=b_g,
        b_a=b_a,
        path_t_ns=path_t,
        path_G=gt.position(path_t) - p_G_I[0],
    )


def gravity_error_deg(g_est: np.ndarray, g_true: np.ndarray) -> float:
    """Angle between two gravity vectors in degrees."""
    a = np.asarray(g_est, float)
    b = np.asarray(g_true, float)
    c = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def velocity_error_mps(v_est: np.ndarray, v_true: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(v_est, float) - np.asarray(v_true, float)))


def scale_error_pct(s_est: float, s_true: float) -> float:
    return float(100.0 * abs(s_est - s_true) / abs(s_true))


ERROR_KEYS = tuple(
    f"{q}_{stage}"
    for stage in ("linear", "refined")
    for q in ("gravity_deg", "velocity_mps", "scale_pct")
)


def errors_for(truth: Truth | None, linear=None, refined=None) -> dict:
    """gravity_deg_*, velocity_mps_*, scale_pct_* for the linear and refined stages.

    None where the stage or the truth is missing; no scale error for a solution that is
    metric by construction (``metric``: dongsi, lc's VI-BA, dep_const's closed form) or
    without a recorded true scale.
    """
    out: dict = dict.fromkeys(ERROR_KEYS)
    if truth is None:
        return out
    for stage, est in (("linear", linear), ("refined", refined)):
        if est is None:
            continue
        out[f"gravity_deg_{stage}"] = gravity_error_deg(est.g_I0, truth.g_I0)
        out[f"velocity_mps_{stage}"] = velocity_error_mps(est.v_I0, truth.v_I0)
        metric = bool(getattr(est, "metric", False))
        if truth.scale is not None and not metric:
            out[f"scale_pct_{stage}"] = scale_error_pct(float(est.scale), truth.scale)
    return out
