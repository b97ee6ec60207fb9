"""The tracking loop: from the initializer's newest keyframe to t_end, frame by frame.

Every camera frame goes through the continuous KLT (``features/tracker.py`` on the model
grid: tracks stay continuous at the camera rate and are replenished); every
track_keyframe_every-th frame is a keyframe of the smoother (``smoother.VioSmoother``), whose
IMU factor is preintegrated from the previous keyframe at the current bias estimate. The
online estimate of a frame is the newest state right after it (other frames: the last
keyframe's state propagated by the IMU). The loop stops at the first track.diverged or
track.lost (``failures``); track.ate needs the truth and is decided by ``evaluate``.

Monocular, as the paper: one camera, no depth, no stereo.
"""

from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np
from scipy.spatial.transform import Rotation

from ffinit_core.errors import DataError
from ffinit_core.features.tracker import FeatureTracker
from ffinit_core.imu import combined_params, preintegrate
from ffinit_core.options import InitConfig, TrackerOptions
from ffinit_core.track import failures
from ffinit_core.track.records import SensorData, TrackResult, TrackStart
from ffinit_core.track.smoother import VioSmoother
from ffinit_core.track.timing import now

#: frames decoded together (CameraFrames decodes them on parallel threads)
PREFETCH = 8
#: the start must be a camera frame (within this many ns)
START_TOLERANCE_NS = 1_000_000


def klt_options(config: InitConfig) -> TrackerOptions:
    """The tracker group's KLT settings with the VIO's feature count and spacing, on the grid."""
    return replace(
        config.tracker,
        max_features=config.track.max_features,
        min_distance_px=config.track.min_distance_px,
        images="grid",
    )


def _pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def tracked_frames(data: SensorData, start: TrackStart, t_end_ns: int) -> list[int]:
    """Frame indices from the start's newest keyframe to t_end_ns (inclusive), within the IMU."""
    t_start = int(start.t_ns[-1])
    f0 = int(np.argmin(np.abs(data.frame_t_ns - t_start)))
    if abs(int(data.frame_t_ns[f0]) - t_start) > START_TOLERANCE_NS:
        raise DataError("cam0", None, f"a camera frame at the start {t_start} ns")
    t_last = min(int(t_end_ns), int(data.imu.t_ns[-1]))
    return [f for f in range(f0, len(data.frame_t_ns)) if data.frame_t_ns[f] <= t_last]


def run_vio(
    data: SensorData, start: TrackStart, t_end_ns: int, config: InitConfig | None = None
) -> TrackResult:
    """Track from start.t_ns[-1] to t_end_ns (see module doc); never raises for a diverging
    or lost track (its Failure is in the result)."""
    config = config or InitConfig()
    opts = config.track
    frames = tracked_frames(data, start, t_end_ns)
    n = len(frames)
    out = {
        "p": np.full((n, 3), np.nan), "q": np.full((n, 4), np.nan), "v": np.full((n, 3), np.nan),
        "bg": np.full((n, 3), np.nan), "ba": np.full((n, 3), np.nan),
        "kf": np.zeros(n, bool), "tracks": np.zeros(n, int), "obs": np.zeros(n, int),
        "lms": np.zeros(n, int), "klt": np.zeros((n, 2)), "factors": np.zeros((n, 2)),
        "update": np.zeros((n, 2)),
    }  # fmt: skip
    params = combined_params(data.noise, data.gravity)
    klt = FeatureTracker(klt_options(config), data.camera, history=False)
    sm = VioSmoother(data.camera.K, data.T_I_C, opts)
    lost = failures.LostMonitor(opts.lost_min_tracks, opts.lost_frames)
    failure, failed_at = None, None
    last_kf_t = int(start.t_ns[-1])
    images: dict[int, np.ndarray] = {}
    for row, f in enumerate(frames):
        if f not in images:
            batch = frames[row : row + PREFETCH]
            images = dict(zip(batch, data.images(batch), strict=True))
        t_ns = int(data.frame_t_ns[f])
        tic = now()
        klt.feed(images.pop(f), f, t_ns)
        ids, px = klt.live()
        out["klt"][row] = 1e3 * (now() - tic)
        out["tracks"][row] = ids.size
        is_kf = row % opts.keyframe_every == 0
        try:
            if row == 0:
                T0 = _pose(start.R_G_I[-1], start.p_G_I[-1])
                sm.start(t_ns, T0, start.v_G_I[-1], start.b_g, start.b_a, start.cov)
            elif is_kf:
                tic = now()
                _, _, bg, ba = sm.newest()
                pim = preintegrate(data.imu, last_kf_t, t_ns, bg, ba, params)
                t_imu = now() - tic
                info = sm.add_keyframe(t_ns, pim, ids, px)
                out["factors"][row] = 1e3 * t_imu + sm.last_build_ms
                out["update"][row] = sm.last_update_ms
                out["obs"][row], out["lms"][row] = info["obs"], info["landmarks"]
            if is_kf:
                last_kf_t = t_ns
                T, v, bg, ba = sm.newest()
            else:
                T0, v0, bg, ba = sm.newest()
                pim = preintegrate(data.imu, last_kf_t, t_ns, bg, ba, params)
                state = pim.predict(
                    gtsam.NavState(gtsam.Pose3(T0), v0), gtsam.imuBias.ConstantBias(ba, bg)
                )
                T, v = state.pose().matrix(), np.asarray(state.velocity())
        except RuntimeError as exc:  # gtsam: indeterminant system, a key it lost, ...
            failure, failed_at = failures.solver_failure(exc), row
            break
        out["kf"][row] = is_kf
        out["p"][row], out["v"][row] = T[:3, 3], v
        out["q"][row] = Rotation.from_matrix(T[:3, :3]).as_quat()
        out["bg"][row], out["ba"][row] = bg, ba
        failure = failures.diverged(T[:3, 3], v, bg, ba, opts) or lost.update(ids.size)
        if failure is not None:
            failed_at = row
            break
    timing = {k: out[k][:, 0] for k in ("klt", "factors", "update")}
    timing |= {f"{k}_cpu": out[k][:, 1] for k in ("klt", "factors", "update")}
    return TrackResult(
        t_ns=data.frame_t_ns[frames].astype(np.int64),
        p_G_I=out["p"], q_G_I=out["q"], v_G_I=out["v"], b_g=out["bg"], b_a=out["ba"],
        is_keyframe=out["kf"], num_tracks=out["tracks"], num_obs=out["obs"],
        num_landmarks=out["lms"], timing_ms=timing, failure=failure, failed_at=failed_at,
    )  # fmt: skip
