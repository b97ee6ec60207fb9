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
from ffinit_core.types import ImuData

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


#: feature runs a SensorData keeps (FrameFeatures), least recently used dropped
FEATURE_RUNS = 2


class FrameFeatures:
    """The VIO's KLT from camera frame f0 on, fed one frame at a time on demand and kept.

    A frame's tracks depend only on the frames since f0 and the options, never on the
    smoother, so trackers starting at the same frame (several methods initialized at the
    same time, as in an evaluation segment) share one run: the same (ids, pixels) each would
    compute, bit for bit. ``at(row)`` also gives the (wall, cpu) ms that frame's feed took
    when it was computed, so each tracker reports its KLT time as if it ran alone.
    """

    def __init__(self, data: SensorData, f0: int, options: TrackerOptions):
        self.data, self.f0 = data, int(f0)
        self.klt = FeatureTracker(options, data.camera, history=False)
        self.rows: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._images: dict[int, np.ndarray] = {}

    def at(self, row: int, last_frame: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ids, px, ms [wall, cpu]) of frame f0 + row (fed now if not yet; images decoded
        PREFETCH at a time, never past last_frame)."""
        while len(self.rows) <= row:
            f = self.f0 + len(self.rows)
            if f not in self._images:
                batch = list(range(f, min(f + PREFETCH, last_frame + 1)))
                self._images = dict(zip(batch, self.data.images(batch), strict=True))
            tic = now()
            self.klt.feed(self._images.pop(f), f, int(self.data.frame_t_ns[f]))
            ids, px = self.klt.live()
            self.rows.append((ids, px, 1e3 * (now() - tic)))
        ids, px, ms = self.rows[row]
        return ids.copy(), px.copy(), ms


def frame_features(data: SensorData, f0: int, options: TrackerOptions) -> FrameFeatures:
    """The data's feature run from frame f0 with these options (a new one if none).
    Keyed by the image source too: a copy of the data with other images (a test's blanked
    frames, a substituted ingredient) shares the dict but never the runs."""
    runs = data.feature_runs
    key = (int(f0), options, data.images)
    if key in runs:
        runs[key] = runs.pop(key)  # most recently used last
    else:
        runs[key] = FrameFeatures(data, f0, options)
        while len(runs) > FEATURE_RUNS:
            runs.pop(next(iter(runs)))
    return runs[key]


#: IMU samples kept beyond each end of a preintegration interval (imu.preintegrate's spline
#: reads 4): the same pieces, without interpolating over the whole recording every time
IMU_MARGIN = 8


def _imu_around(imu: ImuData, t0_ns: int, t1_ns: int) -> ImuData:
    i0 = max(int(np.searchsorted(imu.t_ns, t0_ns, side="left")) - IMU_MARGIN, 0)
    i1 = min(int(np.searchsorted(imu.t_ns, t1_ns, side="right")) + IMU_MARGIN, len(imu))
    return ImuData(imu.t_ns[i0:i1], imu.gyro[i0:i1], imu.accel[i0:i1])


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
        "rejected": np.zeros(n, int),
        "lms": np.zeros(n, int), "klt": np.zeros((n, 2)), "factors": np.zeros((n, 2)),
        "update": np.zeros((n, 2)), "propagate": np.zeros((n, 2)),
        "R": np.full((n, 3, 3), np.nan),
    }  # fmt: skip
    params = combined_params(data.noise, data.gravity)
    features = frame_features(data, frames[0], klt_options(config)) if frames else None
    sm = VioSmoother(data.camera.K, data.T_I_C, opts)
    lost = failures.LostMonitor(opts.lost_min_tracks, opts.lost_frames)
    failure, failed_at = None, None
    last_kf_t = int(start.t_ns[-1])
    for row, f in enumerate(frames):
        t_ns = int(data.frame_t_ns[f])
        ids, px, out["klt"][row] = features.at(row, frames[-1])
        out["tracks"][row] = ids.size
        is_kf = row % opts.keyframe_every == 0
        try:
            if row == 0:
                T0 = _pose(start.R_G_I[-1], start.p_G_I[-1])
                sm.start(t_ns, T0, start.v_G_I[-1], start.b_g, start.b_a, start.cov)
            elif is_kf:
                tic = now()
                _, _, bg, ba = sm.newest()
                imu = _imu_around(data.imu, last_kf_t, t_ns)
                pim = preintegrate(imu, last_kf_t, t_ns, bg, ba, params)
                t_imu = now() - tic
                info = sm.add_keyframe(t_ns, pim, ids, px)
                out["factors"][row] = 1e3 * t_imu + sm.last_build_ms
                out["update"][row] = sm.last_update_ms
                out["obs"][row], out["lms"][row] = info["obs"], info["landmarks"]
                out["rejected"][row] = info["rejected"]
            if is_kf:
                last_kf_t = t_ns
                T, v, bg, ba = sm.newest()
            else:  # the online state between keyframes: the IMU from the last one (one
                # piece per sample interval: only the keyframes' factors need the spline)
                tic = now()
                T0, v0, bg, ba = sm.newest()
                imu = _imu_around(data.imu, last_kf_t, t_ns)
                pim = preintegrate(imu, last_kf_t, t_ns, bg, ba, params, substeps=1)
                state = pim.predict(
                    gtsam.NavState(gtsam.Pose3(T0), v0), gtsam.imuBias.ConstantBias(ba, bg)
                )
                T, v = state.pose().matrix(), np.asarray(state.velocity())
                out["propagate"][row] = 1e3 * (now() - tic)
        except RuntimeError as exc:  # gtsam: indeterminant system, a key it lost, ...
            failure, failed_at = failures.solver_failure(exc), row
            break
        out["kf"][row] = is_kf
        out["p"][row], out["v"][row] = T[:3, 3], v
        out["R"][row] = T[:3, :3]
        out["bg"][row], out["ba"][row] = bg, ba
        failure = failures.diverged(T[:3, 3], v, bg, ba, opts) or lost.update(ids.size)
        if failure is not None:
            failed_at = row
            break
    done = np.isfinite(out["R"][:, 0, 0])
    if np.any(done):
        out["q"][done] = Rotation.from_matrix(out["R"][done]).as_quat()
    parts = ("klt", "factors", "update", "propagate")
    timing = {k: out[k][:, 0] for k in parts} | {f"{k}_cpu": out[k][:, 1] for k in parts}
    return TrackResult(
        t_ns=data.frame_t_ns[frames].astype(np.int64),
        p_G_I=out["p"], q_G_I=out["q"], v_G_I=out["v"], b_g=out["bg"], b_a=out["ba"],
        is_keyframe=out["kf"], num_tracks=out["tracks"], num_obs=out["obs"],
        num_rejected=out["rejected"],
        num_landmarks=out["lms"], timing_ms=timing, failure=failure, failed_at=failed_at,
        solver_fallbacks=sm.solver.fallbacks,
    )  # fmt: skip
