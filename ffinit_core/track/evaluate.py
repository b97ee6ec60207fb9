"""Track one initialization and score it as the paper does (DESIGN.md §7).

``track_result(sequence, InitResult)`` (the one call for a UI) and
``track_initialization(sequence, start, t_end_ns, config)`` run the VIO from the start
(``start.start_from_result(InitResult)``) to t_end_ns and score it against the sequence's
ground truth:

- **Win. ATE**: the init window's keyframes, 4-DoF aligned on their own;
- **Traj. ATE**: the window's keyframes before the newest, then every tracked frame (the
  online estimates), 4-DoF aligned together: the "entire 10-second window" of the paper;
- position RMSE (m) and orientation RMSE (°), no scale correction;
- the paper's criterion (iii): no track.diverged / track.lost and Traj. ATE < track_ate_bound,
  else track.ate.

``window_ate(result)`` is Win. ATE from an InitResult alone (its keyframes and its Truth),
what the evaluation reports when it does not track.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from ffinit_core.errors import DataError
from ffinit_core.options import InitConfig
from ffinit_core.track import failures, metrics
from ffinit_core.track.inputs import sensor_data
from ffinit_core.track.records import SensorData, TrackOutcome, TrackStart
from ffinit_core.track.vio import run_vio


def window_ate(result: Any) -> tuple[float, float] | None:
    """(Win. ATE m, deg) of an InitResult's refined keyframes against its Truth, or None."""
    ref, truth = getattr(result, "refined", None), getattr(result, "truth", None)
    if ref is None or truth is None or getattr(truth, "R_G_Ii", None) is None:
        return None
    p, R = np.asarray(ref.p_G_Ii, float), np.asarray(ref.R_G_Ii, float)
    p_t, R_t = np.asarray(truth.p_G_Ii, float), np.asarray(truth.R_G_Ii, float)
    if p.shape != p_t.shape:
        return None
    return metrics.ate_rmse(p, p_t), metrics.ate_rot_deg(p, R, p_t, R_t)


def _truth(sequence: Any, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    gt = getattr(sequence, "gt", None)
    if gt is None or not gt.contains(t_ns):
        raise DataError(getattr(sequence, "root", "?"), None, "ground truth over the tracked time")
    return gt.position(t_ns), gt.rotation(t_ns).as_matrix()


def track_initialization(
    sequence: Any,
    start: TrackStart,
    t_end_ns: int,
    config: InitConfig | None = None,
    data: SensorData | None = None,
) -> TrackOutcome:
    """Track from start to t_end_ns and score it (module doc); data: other sensor data to
    track on (default: the sequence's own, ``inputs.sensor_data``)."""
    config = config or InitConfig()
    tic = time.perf_counter()
    data = data or sensor_data(sequence, gravity=config.gravity)
    res = run_vio(data, start, int(t_end_ns), config)
    ms = 1e3 * (time.perf_counter() - tic)
    nw = int(start.t_ns.shape[0]) - 1  # the newest keyframe is the track's row 0
    t_ns = np.concatenate([start.t_ns[:-1], res.t_ns]).astype(np.int64)
    R_tr = np.full((res.t_ns.shape[0], 3, 3), np.nan)
    ok = res.tracked
    if np.any(ok):
        R_tr[ok] = Rotation.from_quat(res.q_G_I[ok]).as_matrix()
    p_est = np.concatenate([start.p_G_I[:-1], res.p_G_I])
    R_est = np.concatenate([start.R_G_I[:-1], R_tr])
    p_true, R_true = _truth(sequence, t_ns)
    R_al, t_al, err = metrics.aligned_errors(p_est, p_true)
    n_win = nw + 1
    win_m = metrics.ate_rmse(start.p_G_I, p_true[:n_win])
    win_deg = metrics.ate_rot_deg(start.p_G_I, start.R_G_I, p_true[:n_win], R_true[:n_win])
    traj_m = metrics.ate_rmse(p_est, p_true)
    traj_deg = metrics.ate_rot_deg(p_est, R_est, p_true, R_true)
    failure = res.failure or failures.ate_failure(traj_m, config.track.ate_bound_m)
    return TrackOutcome(
        start=start, result=res, t_ns=t_ns, n_window=n_win, p_est=p_est, R_est=R_est,
        p_true=p_true, R_true=R_true, R_align=R_al, t_align=t_al, error_m=err,
        win_ate_m=win_m, win_ate_deg=win_deg,
        traj_ate_m=traj_m if np.isfinite(traj_m) else None,
        traj_ate_deg=traj_deg if np.isfinite(traj_deg) else None,
        failure=failure, ms=ms,
    )  # fmt: skip


def track_result(
    sequence: Any,
    result: Any,
    config: InitConfig | None = None,
    t_end_ns: int | None = None,
    data: SensorData | None = None,
) -> TrackOutcome:
    """An InitResult tracked on its sequence and scored: the one call a UI needs.

    t_end_ns: default the init window's start + track_window (10 s: the paper's window), cut
    to the sequence's end. The outcome holds the per-frame poses (``p_est`` / ``R_est``, with
    ``error_m`` against ``p_true``), Win. ATE, Traj. ATE and the failure (None: tracked).
    Raises ConfigError when the result is not a successful initialization."""
    from ffinit_core.track.start import start_from_result

    config = config or InitConfig()
    start = start_from_result(result)
    if t_end_ns is None:
        t_end_ns = int(start.t_ns[0]) + int(round(config.track.window_s * 1e9))
    t_end_ns = min(int(t_end_ns), int(np.asarray(sequence.frames.t_ns)[-1]))
    return track_initialization(sequence, start, t_end_ns, config, data)
