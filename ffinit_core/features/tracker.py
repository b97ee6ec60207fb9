"""A continuous KLT feature tracker over consecutive camera frames, with its track database.

The tracker OpenVINS runs for its initializer (``ov_core`` TrackKLT, facts in
docs/baselines.md), written for this project: every frame is fed in order; the features
alive in the previous frame are followed into the new one by pyramidal Lucas-Kanade, and a
step is kept only when

- tracking back lands within ``tracker_fb_threshold`` px of where it started (the
  forward-backward check; 0 turns it off),
- a fundamental-matrix RANSAC between the two frames' undistorted points accepts it
  (``tracker_ransac``; threshold 2 px over the largest focal length, as OpenVINS),
- it stays inside the image.

Before each step the live features are thinned and topped off (``detect_grid``): features
closer than ``tracker_min_distance`` px to another one or within BORDER_PX of the border
are dropped, and when fewer than ``tracker_features`` - min(20, half of it) remain, FAST
corners are detected in the cells of a ``tracker_grid`` x ``tracker_grid`` grid that hold
too few features, refined to sub-pixel and added where the spacing allows. Below
MIN_TRACKED live features the tracker restarts from a fresh detection. Every feature has an
id (increasing, never reused); its observations (frame index, time, pixel) are kept in a
``TrackDatabase``.

One deviation from OpenVINS: a feature's observation in the frame it is detected in is
recorded (OpenVINS records only the frames it is tracked into). OpenVINS's tracker runs for
the whole sequence, so features alive at a window's start do have observations there; an
attempt here is a stateless function of its window and starts its tracker at the window's
first frame, which would otherwise never be observed.

Works on raw camera frames (pixels of the raw camera, any distortion model: ``camera`` is a
``camera.CameraModel``) or on the model grid (``camera.PinholeGrid``): the camera only turns
pixels into normalized coordinates (``camera.unproject``) for the RANSAC and the dense view.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from ffinit_core.errors import ConfigError
from ffinit_core.options import TrackerOptions

#: Features within this many pixels of the image border are dropped (OpenVINS: 10).
BORDER_PX = 10
#: Fewer live features than this after a step: all are lost, detection starts over (OpenVINS).
MIN_TRACKED = 10
#: Lucas-Kanade stopping rule (OpenVINS: 30 iterations or 0.01 px).
LK_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)
#: Sub-pixel refinement of new corners (OpenVINS: 5x5 window, 20 iterations, 0.001 px).
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.001)
#: RANSAC of the fundamental matrix: threshold in px (over the focal length) and confidence.
RANSAC_PX = 2.0
RANSAC_CONFIDENCE = 0.999


@dataclass
class FeatureTrack:
    """One feature's observations in time order: frame_index [K] (into sequence.frames),
    t_ns [K] int64, pixels [K,2] (u right, v down, in the tracker's images)."""

    id: int
    frame_index: np.ndarray
    t_ns: np.ndarray
    pixels: np.ndarray


@dataclass
class FrameTracks:
    """Dense view of tracks over F frames: ids [T] (ascending), frame_index [F] and
    t_ns [F] (ascending), pixels [T,F,2] (NaN where not observed) in the tracker's images,
    uv [T,F,2] their normalized coordinates (x/z, y/z, in the camera frame C).
    """

    ids: np.ndarray
    frame_index: np.ndarray
    t_ns: np.ndarray
    pixels: np.ndarray
    uv: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        """[T,F] bool: the feature is observed in the frame (and has a normalized ray)."""
        return np.isfinite(self.uv[..., 0])

    @property
    def num_tracks(self) -> int:
        return int(self.ids.shape[0])

    @property
    def num_frames(self) -> int:
        return int(self.frame_index.shape[0])

    def subset(self, mask: np.ndarray) -> FrameTracks:
        """The features selected by mask [T] (bool or indices)."""
        return FrameTracks(self.ids[mask], self.frame_index, self.t_ns, self.pixels[mask],
                           self.uv[mask])  # fmt: skip

    def at_frames(self, frame_index: np.ndarray, min_observations: int = 1) -> FrameTracks:
        """The columns of the given frames (which must be among self.frame_index), keeping
        the features observed in at least min_observations of them."""
        want = np.asarray(frame_index, dtype=np.int64)
        cols = np.searchsorted(self.frame_index, want)
        if np.any(cols >= self.num_frames) or np.any(self.frame_index[cols] != want):
            raise ValueError(f"frames {want.tolist()} are not all among the tracked frames")
        out = FrameTracks(self.ids, want, self.t_ns[cols], self.pixels[:, cols],
                          self.uv[:, cols])  # fmt: skip
        return out.subset(out.valid.sum(axis=1) >= min_observations)


class TrackDatabase:
    """Observations of every feature, stored per frame (one block per fed frame).

    ``prune_before(t_ns)`` drops the frames older than t_ns (and features left without an
    observation): a tracker that runs over a long sequence keeps a bounded database.
    """

    def __init__(self) -> None:
        self._frames: list[tuple[int, int, np.ndarray, np.ndarray]] = []  # (index, t, ids, px)

    def add(self, frame_index: int, t_ns: int, ids: np.ndarray, pixels: np.ndarray) -> None:
        """Observations of features ids [m] at pixels [m,2] in one frame (frames in order;
        a frame given twice is merged)."""
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        if self._frames and self._frames[-1][0] == int(frame_index):
            f, t, old_ids, old_px = self._frames.pop()
            ids, px = np.concatenate([old_ids, ids]), np.concatenate([old_px, px])
        elif self._frames and int(t_ns) < self._frames[-1][1]:
            raise ValueError("frames must be added in time order")
        order = np.argsort(ids, kind="stable")
        self._frames.append((int(frame_index), int(t_ns), ids[order], px[order]))

    @property
    def frame_index(self) -> np.ndarray:
        return np.array([f[0] for f in self._frames], dtype=np.int64)

    @property
    def t_ns(self) -> np.ndarray:
        return np.array([f[1] for f in self._frames], dtype=np.int64)

    @property
    def ids(self) -> np.ndarray:
        """Ids of every feature with an observation, ascending."""
        if not self._frames:
            return np.zeros(0, dtype=np.int64)
        return np.unique(np.concatenate([f[2] for f in self._frames]))

    @property
    def num_features(self) -> int:
        return int(self.ids.shape[0])

    @property
    def num_observations(self) -> int:
        return int(sum(f[2].shape[0] for f in self._frames))

    def feature(self, feature_id: int) -> FeatureTrack:
        """One feature's observations (empty arrays when it has none)."""
        rows = []
        for f, t, ids, px in self._frames:
            j = int(np.searchsorted(ids, feature_id))
            if j < ids.size and ids[j] == feature_id:
                rows.append((f, t, px[j]))
        return FeatureTrack(
            int(feature_id),
            np.array([r[0] for r in rows], dtype=np.int64),
            np.array([r[1] for r in rows], dtype=np.int64),
            np.array([r[2] for r in rows], dtype=np.float64).reshape(-1, 2),
        )

    def prune_before(self, t_ns: int) -> None:
        """Drop every frame older than t_ns."""
        self._frames = [f for f in self._frames if f[1] >= int(t_ns)]

    def dense(self, camera: Any) -> FrameTracks:
        """All frames and features as a FrameTracks (normalized coordinates from camera)."""
        ids = self.ids
        F = len(self._frames)
        pixels = np.full((ids.shape[0], F, 2), np.nan)
        for k, (_, _, fid, px) in enumerate(self._frames):
            pixels[np.searchsorted(ids, fid), k] = px
        uv = np.full_like(pixels, np.nan)
        seen = np.isfinite(pixels[..., 0])
        if np.any(seen):
            rays = camera.unproject(pixels[seen])
            uv[seen] = rays[:, :2]
        return FrameTracks(ids, self.frame_index, self.t_ns, pixels, uv)


@dataclass
class _Live:
    """The features alive in the previous frame: pixels [m,2] float32, ids [m]."""

    pixels: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))


class FeatureTracker:
    """Feed frames in time order (``feed``); the observations go to ``database``.

    camera: turns pixels into normalized coordinates (``unproject``, rays with z = 1) and
    gives the focal length of the RANSAC threshold (``intrinsics`` [fx, fy, cx, cy]).
    history: keep every observation in ``database`` (False: only ``live()`` is kept, for a
    consumer that runs over a whole sequence and keeps its own per-track state: the VIO).
    """

    def __init__(self, options: TrackerOptions, camera: Any, history: bool = True):
        self.options = options
        self.camera = camera
        self.history = bool(history)
        self.database = TrackDatabase()
        self._max_focal = float(np.max(np.asarray(camera.intrinsics, float)[:2]))
        self._prev: np.ndarray | None = None
        self._prev_frame: tuple[int, int] | None = None
        self._live = _Live()
        self._next_id = 0
        self._fast = cv2.FastFeatureDetector_create(int(options.fast_threshold), True)

    def feed(self, image: np.ndarray, frame_index: int, t_ns: int) -> None:
        """Track the live features into this frame (grayscale uint8 [H,W])."""
        img = np.asarray(image)
        if img.ndim != 2 or img.dtype != np.uint8:
            raise ConfigError("image", f"array {img.shape} {img.dtype}", "grayscale uint8 [H, W]")
        if self.options.equalize:
            img = cv2.equalizeHist(img)
        if self._prev is None or self._live.ids.size == 0:
            # first frame, or everything was lost: detect here, nothing to track yet
            self._live = _Live()
            self._top_off(img, int(frame_index), int(t_ns))
        else:
            # top off in the previous frame, then follow every live feature into this one
            self._top_off(self._prev, *self._prev_frame)
            self._step(img, int(frame_index), int(t_ns))
        self._prev, self._prev_frame = img, (int(frame_index), int(t_ns))

    def live(self) -> tuple[np.ndarray, np.ndarray]:
        """(ids [m] int64, pixels [m,2] float64) of the features in the last fed frame: the
        ones tracked into it (or detected in it, when the tracker started there)."""
        return self._live.ids.copy(), self._live.pixels.astype(np.float64)

    def _top_off(self, img: np.ndarray, frame_index: int, t_ns: int) -> None:
        keep, new = detect_grid(img, self._live.pixels, self.options, self._fast)
        new_ids = np.arange(self._next_id, self._next_id + len(new), dtype=np.int64)
        self._next_id += len(new)
        self._live = _Live(
            np.concatenate([self._live.pixels[keep], new]).astype(np.float32),
            np.concatenate([self._live.ids[keep], new_ids]),
        )
        if len(new) and self.history:  # the detection is an observation (module doc)
            self.database.add(frame_index, t_ns, new_ids, new)

    def _step(self, img: np.ndarray, frame_index: int, t_ns: int) -> None:
        live = self._live
        if live.ids.size < MIN_TRACKED:
            self._live = _Live()
            return
        ok, p1 = track_step(self._prev, img, live.pixels, self.options, self.camera,
                            self._max_focal)  # fmt: skip
        self._live = _Live(p1[ok].astype(np.float32), live.ids[ok])
        if np.any(ok) and self.history:
            self.database.add(frame_index, t_ns, live.ids[ok], p1[ok])


def track_step(
    prev: np.ndarray, img: np.ndarray, p0: np.ndarray, opts: TrackerOptions, camera: Any,
    max_focal: float,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Follow points p0 [m,2] from prev into img: (kept [m] bool, new positions [m,2])."""
    h, w = img.shape
    win = (int(opts.lk_window_px), int(opts.lk_window_px))
    pts = p0.reshape(-1, 1, 2).astype(np.float32)
    p1, st, _ = cv2.calcOpticalFlowPyrLK(
        prev, img, pts, pts.copy(), winSize=win, maxLevel=int(opts.lk_levels),
        criteria=LK_CRITERIA, flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
    )  # fmt: skip
    ok = st.ravel() == 1
    p1 = p1.reshape(-1, 2)
    ok &= np.all(np.isfinite(p1), axis=1)
    ok &= (p1[:, 0] >= 0) & (p1[:, 1] >= 0) & (p1[:, 0] <= w - 1) & (p1[:, 1] <= h - 1)
    if opts.fb_threshold_px > 0 and np.any(ok):
        back, st_b, _ = cv2.calcOpticalFlowPyrLK(
            img, prev, p1.reshape(-1, 1, 2), pts.copy(), winSize=win,
            maxLevel=int(opts.lk_levels), criteria=LK_CRITERIA,
            flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
        )  # fmt: skip
        fb = np.linalg.norm(back.reshape(-1, 2) - p0.reshape(-1, 2), axis=1)
        ok &= (st_b.ravel() == 1) & (fb < opts.fb_threshold_px)
    if opts.ransac and ok.sum() >= 8:
        n0 = camera.unproject(p0[ok].astype(np.float64))[:, :2]
        n1 = camera.unproject(p1[ok].astype(np.float64))[:, :2]
        fin = np.all(np.isfinite(n0), axis=1) & np.all(np.isfinite(n1), axis=1)
        inl = np.zeros(int(ok.sum()), dtype=bool)
        if fin.sum() >= 8:
            _, mask = cv2.findFundamentalMat(
                n0[fin], n1[fin], cv2.FM_RANSAC, RANSAC_PX / max_focal, RANSAC_CONFIDENCE
            )
            if mask is not None:
                inl[np.flatnonzero(fin)] = mask.ravel() == 1
        ok[np.flatnonzero(ok)] = inl
    return ok, p1


def detect_grid(
    img: np.ndarray, live: np.ndarray, opts: TrackerOptions, fast: Any = None
) -> tuple[np.ndarray, np.ndarray]:
    """Thin the live features [m,2] and top them off with FAST corners on the grid.

    Returns (indices of the live features kept, new corners [k,2] float32). A live feature is
    dropped within BORDER_PX of the border or in a min_distance cell already taken; new
    corners are detected only when at least min(20, max_features / 2) are missing, in the
    grid cells holding fewer than max(1, per_cell / 2) features (per_cell = max_features /
    cells + 1 strongest corners each), never within min_distance of a kept feature.
    """
    h, w = img.shape
    d = float(opts.min_distance_px)
    n = int(opts.grid)
    occupied = np.zeros((int(h // d) + 1, int(w // d) + 1), dtype=bool)
    count = np.zeros((n, n), dtype=int)
    blocked = np.zeros((h, w), dtype=bool)  # around kept features: no new corner there
    keep = []
    r = int(round(d))
    for k, (x, y) in enumerate(np.asarray(live, float).reshape(-1, 2)):
        if not (BORDER_PX <= x < w - BORDER_PX and BORDER_PX <= y < h - BORDER_PX):
            continue
        cx, cy = int(x / d), int(y / d)
        if occupied[cy, cx]:
            continue
        occupied[cy, cx] = True
        count[min(int(y * n / h), n - 1), min(int(x * n / w), n - 1)] += 1
        xi, yi = int(x), int(y)
        blocked[max(yi - r, 0) : yi + r + 1, max(xi - r, 0) : xi + r + 1] = True
        keep.append(k)
    keep = np.asarray(keep, dtype=int)
    missing = int(opts.max_features) - keep.size
    if missing < min(20, int(0.5 * opts.max_features)):
        return keep, np.zeros((0, 2), np.float32)
    per_cell = int(opts.max_features / (n * n)) + 1
    wanted = max(1, int(0.5 * per_cell))
    fast = fast or cv2.FastFeatureDetector_create(int(opts.fast_threshold), True)
    cw, ch = w // n, h // n  # integer cell sizes (OpenVINS Grider_GRID)
    found = []
    for gy in range(n):
        for gx in range(n):
            if count[gy, gx] >= wanted:
                continue
            x0, y0 = gx * cw, gy * ch
            kps = fast.detect(img[y0 : y0 + ch, x0 : x0 + cw], None)
            kps = sorted(kps, key=lambda kp: -kp.response)[:per_cell]
            for kp in kps:
                u, v = kp.pt[0] + x0, kp.pt[1] + y0
                if not blocked[int(v), int(u)]:
                    found.append((u, v))
    if not found:
        return keep, np.zeros((0, 2), np.float32)
    corners = np.asarray(found, np.float32).reshape(-1, 1, 2)
    corners = cv2.cornerSubPix(img, corners, (5, 5), (-1, -1), SUBPIX_CRITERIA).reshape(-1, 2)
    new = []
    for u, v in corners:
        if not (BORDER_PX <= u < w - BORDER_PX and BORDER_PX <= v < h - BORDER_PX):
            continue
        cx, cy = int(u / d), int(v / d)
        if occupied[cy, cx]:
            continue
        occupied[cy, cx] = True
        new.append((u, v))
    return keep, np.asarray(new, np.float32).reshape(-1, 2)


def track_frames(
    images: list[np.ndarray] | np.ndarray,
    frame_index: np.ndarray,
    t_ns: np.ndarray,
    camera: Any,
    options: TrackerOptions,
) -> FrameTracks:
    """Run a fresh tracker over consecutive frames and return its tracks (dense view).

    images [F] grayscale uint8 [H,W]; frame_index [F] into sequence.frames; t_ns [F] int64.
    """
    frame_index = np.asarray(frame_index, dtype=np.int64)
    t_ns = np.asarray(t_ns, dtype=np.int64)
    if len(images) != frame_index.size or frame_index.size != t_ns.size:
        raise ConfigError("images", f"{len(images)} images", f"{frame_index.size} frames")
    tracker = FeatureTracker(options, camera)
    for img, f, t in zip(images, frame_index, t_ns, strict=True):
        tracker.feed(img, int(f), int(t))
    tracks = tracker.database.dense(camera)
    # frames without any observation still get their (empty) column
    if tracks.num_frames != frame_index.size:
        full = np.full((tracks.num_tracks, frame_index.size, 2), np.nan)
        cols = np.searchsorted(frame_index, tracks.frame_index)
        full[:, cols] = tracks.pixels
        uv = np.full_like(full, np.nan)
        uv[:, cols] = tracks.uv
        tracks = FrameTracks(tracks.ids, frame_index, t_ns, full, uv)
    return tracks
