"""The attempt's window and keyframes (DESIGN §5): what data the initializer may use.

The window [t_new - L, t_new] ends at a camera frame; of its camera frames N keyframes are
kept, spread uniformly, always the first and the last. It is refused (failure ``obs``) when
the sequence cannot fill it (too few frames, the window starts before the sequence), when the
IMU does not cover it or has a gap, when a keyframe image is missing or unreadable, and when
the gyro shows too little rotation for gravity and scale to be observable.
"""

from __future__ import annotations

import numpy as np

from ffinit_core.errors import DataError
from ffinit_core.init import checks
from ffinit_core.init.records import Excitation, Failure, Window
from ffinit_core.types import NS_PER_S

#: Camera timestamps within this of the window start still belong to the window (clock jitter).
START_TOLERANCE_NS = 1_000_000


def attempt_times(
    frame_t_ns: np.ndarray, window_s: float, start_ns: int | None = None, end_ns: int | None = None
) -> np.ndarray:
    """Camera-frame times that end a full window: t >= start + L (within the start
    tolerance) and t < end; start defaults to the first frame, end to after the last.

    The one definition of "the attempts of a window length", used by the session (the
    panel's window slider), the evaluation's segments and ffinit-predict.
    """
    t = np.asarray(frame_t_ns, dtype=np.int64)
    if t.size == 0:
        return t
    start = int(t[0]) if start_ns is None else int(start_ns)
    keep = t >= start + int(round(window_s * NS_PER_S)) - START_TOLERANCE_NS
    if end_ns is not None:
        keep &= t < int(end_ns)
    return t[keep]


def keyframe_positions(n_frames: int, n_keyframes: int) -> np.ndarray:
    """Indices of n_keyframes among n_frames, uniform, first and last included."""
    return np.unique(np.round(np.linspace(0, n_frames - 1, n_keyframes)).astype(int))


def window_span(frames, t_new_ns: int, window_s: float) -> tuple[int, int]:
    """(t_start_ns, t_new_ns) of the window ending at the camera frame nearest t_new_ns."""
    t_new = int(frames.t_ns[frames.nearest(int(t_new_ns))])
    return t_new - int(round(window_s * NS_PER_S)), t_new


def window_frames(frame_t_ns: np.ndarray, t_start_ns: int, t_new_ns: int) -> np.ndarray:
    """Indices of every camera frame in [t_start, t_new] (start within the tolerance): the
    frames the keyframes are chosen from, and those a continuous feature tracker follows."""
    t = np.asarray(frame_t_ns, dtype=np.int64)
    return np.flatnonzero((t >= int(t_start_ns) - START_TOLERANCE_NS) & (t <= int(t_new_ns)))


def select_window(sequence, t_new_ns: int, config, load_images: bool = True) -> Window | Failure:
    """Window ending at the camera frame nearest t_new_ns, or the obs.* failure refusing it.

    With load_images the keyframe images are loaded and resampled onto the model grid
    (camera.model_grid_for(sequence)), as uint8 [N,H,W] in window.images.
    """
    win = keyframe_window(sequence, t_new_ns, config)
    if isinstance(win, Failure):
        return win
    fail = accept_window(sequence, win, config, load_images)
    return win if fail is None else fail


def accept_window(sequence, window: Window, config, load_images: bool = True) -> Failure | None:
    """The IMU gates of the window, then (load_images) its keyframe images into
    window.images; the first refusal, or None."""
    fail = check_excitation(window, config)
    if fail is not None or not load_images:
        return fail
    images = load_keyframe_images(sequence, window.frame_index)
    if isinstance(images, Failure):
        return checks.gate("obs.missing_image", None, None, images.message, passed=False)
    window.images = images
    return None


def keyframe_window(sequence, t_new_ns: int, config) -> Window | Failure:
    """The window's frames, keyframes and IMU measures (gap, rotation), refused only when the
    sequence cannot fill it (no frames, it starts before the first frame, too few frames)."""
    from ffinit_core import imu as imu_mod

    frames = sequence.frames
    if len(frames) == 0:
        return Failure("obs", "obs.no_frames", "the sequence has no camera frames")
    t_start, t_new = window_span(frames, t_new_ns, config.window.window_s)
    # decided in integer ns, as attempt_times does; reported in seconds
    since_first_ns = t_new - int(frames.t_ns[0])
    need_ns = (t_new - t_start) - START_TOLERANCE_NS
    fail = checks.gate(
        "obs.window_outside",
        since_first_ns / NS_PER_S,
        need_ns / NS_PER_S,
        lambda: (
            f"window of {config.window.window_s:g} s starts "
            f"{(int(frames.t_ns[0]) - t_start) / NS_PER_S:.3f} s before the first frame"
        ),
        passed=since_first_ns >= need_ns,
    )
    if fail is not None:
        return fail
    in_win = window_frames(frames.t_ns, t_start, t_new)
    fail = checks.gate(
        "obs.too_few_frames",
        in_win.size,
        config.window.keyframes,
        lambda: f"{in_win.size} camera frames in the window < {config.window.keyframes} keyframes",
    )
    if fail is not None:
        return fail
    frame_index = in_win[keyframe_positions(in_win.size, config.window.keyframes)]
    t_kf = frames.t_ns[frame_index].astype(np.int64)
    t0 = int(t_kf[0])
    gap = imu_mod.max_gap_s(sequence.imu, t0, t_new)
    rotation = imu_mod.rotation_angle_deg(sequence.imu, t0, t_new) if np.isfinite(gap) else 0.0
    return Window(
        t_new, t_start, frame_index, t_kf, float(rotation), None, float(gap), int(in_win.size)
    )


def check_excitation(window: Window, config) -> Failure | None:
    """The IMU gates of a window: obs.imu_gap, then obs.low_rotation (DESIGN §5)."""
    gap, limit = window.max_imu_gap_s, config.accept.max_imu_gap_s
    fail = checks.gate(
        "obs.imu_gap",
        gap,
        limit,
        lambda: (
            f"{'IMU gap' if np.isfinite(gap) else 'the IMU does not cover the window'}: "
            f"largest gap {gap:.3f} s > {limit:g} s"
        ),
    )
    if fail is not None:
        return fail
    rotation, gate_deg = window.rotation_deg, config.accept.min_rotation_deg
    return checks.gate(
        "obs.low_rotation",
        rotation,
        gate_deg,
        lambda: f"rotation over the window {rotation:.1f} deg < {gate_deg:g} deg",
    )


def excitation(sequence, t_start_ns: int, t_new_ns: int, window: Window | None) -> Excitation:
    """The IMU signal of the window [t_start, t_new] (records.Excitation): what the obs gates
    measured, integrated the way ``imu.rotation_angle_deg`` does (from the first keyframe
    when ``window`` is known, else from t_start), so the curve ends at the gate's value."""
    from ffinit_core import imu as imu_mod

    frames = sequence.frames
    t0 = int(window.t_ns[0]) if window is not None else int(t_start_ns)
    t_ns, gyro, accel = imu_mod.window_signal(sequence.imu, t0, int(t_new_ns))
    dts = np.diff(t_ns) / NS_PER_S
    gyro_norm = np.linalg.norm(gyro, axis=1)
    accel_norm = np.linalg.norm(accel, axis=1)
    rotation = np.concatenate([[0.0], np.degrees(np.cumsum(gyro_norm * dts))])
    in_win = (frames.t_ns >= t_start_ns - START_TOLERANCE_NS) & (frames.t_ns <= t_new_ns)
    return Excitation(
        int(t_start_ns),
        int(t_new_ns),
        t_ns,
        gyro_norm,
        accel_norm,
        rotation,
        float(np.std(accel_norm)) if accel_norm.size else float("nan"),
        np.asarray(frames.t_ns[in_win], np.int64),
        np.asarray(window.t_ns if window is not None else [], np.int64),
    )


def load_keyframe_images(sequence, frame_index: np.ndarray) -> np.ndarray | Failure:
    """Keyframe images resampled onto the model grid, or obs.missing_image naming the file."""
    from ffinit_core.camera import model_grid_for

    grid = model_grid_for(sequence)
    raw = sequence.calib.camera
    out = np.empty((len(frame_index), grid.height, grid.width), np.uint8)
    try:
        images = sequence.frames.load_images(frame_index)
    except (DataError, OSError) as exc:
        return Failure("obs", "obs.missing_image", f"keyframe image: {exc}")
    for k, img in enumerate(images):
        out[k] = grid.remap(img, raw)
    return out
