"""Where the tracker starts: an initializer's result, or the ground truth (tests, benchmarks).

An ``InitResult`` gives the refined keyframe states in its G (gravity-aligned with the yaw
of I0, origin at I0, at the estimated metric scale), the newest keyframe's biases and the
15x15 covariance of the newest state (``CovarianceResult.matrix``: orientation, position,
velocity, b_g, b_a). The tracker continues in that frame; the 4-DoF alignment of the
metrics removes its yaw and origin, nothing else.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from ffinit_core.errors import ConfigError, DataError
from ffinit_core.track.records import TrackStart
from ffinit_core.types import NS_PER_S


def start_from_result(result: Any) -> TrackStart:
    """The TrackStart of a successful InitResult (refined states, newest covariance)."""
    ref = getattr(result, "refined", None)
    cov = getattr(result, "covariance", None)
    win = getattr(result, "window", None)
    if ref is None or cov is None or win is None:
        raise ConfigError(
            "result", getattr(result, "method", "?"),
            "a successful initialization (refined states and their covariance)",
        )  # fmt: skip
    return TrackStart(
        t_ns=np.asarray(win.t_ns, np.int64).copy(),
        R_G_I=np.asarray(ref.R_G_Ii, float).copy(),
        p_G_I=np.asarray(ref.p_G_Ii, float).copy(),
        v_G_I=np.asarray(ref.v_G_Ii, float).copy(),
        b_g=np.asarray(ref.b_g, float).reshape(3).copy(),
        b_a=np.asarray(ref.b_a, float).reshape(3).copy(),
        cov=np.asarray(cov.matrix, float).copy(),
    )


def start_from_truth(
    sequence: Any, t_new_ns: int, cov: np.ndarray, window_s: float = 0.5, keyframes: int = 5
) -> TrackStart:
    """The true state of keyframes spread over [t_new - window_s, t_new] (as the
    initializer's window picks them), true velocity and biases, covariance cov [15,15].

    The positions and rotations are the ground truth's (its world frame, gravity-aligned):
    a start that differs from the truth only by what a test perturbs.
    """
    gt = getattr(sequence, "gt", None)
    if gt is None or gt.biases(int(t_new_ns)) is None:
        raise DataError(getattr(sequence, "root", "?"), None, "ground truth with IMU biases")
    frames = sequence.frames
    i1 = frames.nearest(int(t_new_ns))
    i0 = frames.nearest(int(frames.t_ns[i1]) - int(round(window_s * NS_PER_S)))
    idx = np.unique(np.round(np.linspace(i0, i1, keyframes)).astype(int))
    t = np.asarray(frames.t_ns[idx], np.int64)
    b_g, b_a = gt.biases(int(t[-1]))
    return TrackStart(
        t_ns=t,
        R_G_I=gt.rotation(t).as_matrix(),
        p_G_I=gt.position(t),
        v_G_I=gt.velocity(t),
        b_g=np.asarray(b_g, float).reshape(3),
        b_a=np.asarray(b_a, float).reshape(3),
        cov=np.asarray(cov, float),
    )


def scaled(start: TrackStart, factor: float) -> TrackStart:
    """A scale error: every keyframe position (about the newest) and velocity times factor."""
    p = start.p_G_I[-1] + factor * (start.p_G_I - start.p_G_I[-1])
    return TrackStart(start.t_ns, start.R_G_I, p, factor * start.v_G_I, start.b_g, start.b_a,
                      start.cov)  # fmt: skip


def tilted(
    start: TrackStart, deg: float, axis: tuple[float, float, float] = (1, 0, 0)
) -> TrackStart:
    """A gravity error of deg: the whole start expressed in a frame tilted about a horizontal
    axis of G (R' = R_t R, p' = R_t p, v' = R_t v), which is what a wrong g_I0 does."""
    a = np.asarray(axis, float)
    R_t = Rotation.from_rotvec(np.radians(deg) * a / np.linalg.norm(a)).as_matrix()
    return TrackStart(start.t_ns, R_t @ start.R_G_I, start.p_G_I @ R_t.T, start.v_G_I @ R_t.T,
                      start.b_g, start.b_a, start.cov)  # fmt: skip


def perturbed(
    start: TrackStart, vel_scale: float = 1.0, tilt_deg: float = 0.0,
    axis: tuple[float, float, float] = (1, 0, 0),
) -> TrackStart:  # fmt: skip
    """The newest keyframe's state perturbed as the OpenVINS peer's make_init_json.py
    perturbs its external start: velocity times vel_scale, orientation R_G_I turned by
    tilt_deg about a horizontal axis of G (gravity in the IMU frame tilted by that angle),
    position, biases and the earlier keyframes unchanged. Only the newest state seeds the
    tracker, so this is the start the tracker sees; the earlier keyframes stay true."""
    a = np.asarray(axis, float)
    R_t = Rotation.from_rotvec(np.radians(tilt_deg) * a / np.linalg.norm(a)).as_matrix()
    R, v = start.R_G_I.copy(), start.v_G_I.copy()
    R[-1], v[-1] = R_t @ R[-1], float(vel_scale) * v[-1]
    return TrackStart(start.t_ns, R, start.p_G_I, v, start.b_g, start.b_a, start.cov)
