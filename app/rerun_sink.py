"""Rerun sink: an observer of the initializer that logs every stage under a stable entity tree.

The entity paths below are an API (docs/app.md): layouts, tests and users' scripts rely on
them. Everything 3D is expressed in the display frame W = the estimate's gravity-aligned G
with its origin at I0 (refined estimate if any, else linear, else the truth's gravity), so
estimate and truth are compared as seen from I0 (the yaw of G is free).

Two timelines: ``attempt`` (sequence, one per attempt of the session) and ``sensor_time``
(duration since the sequence's first camera frame, of the attempt's newest frame).

Every log call becomes a ``LogOp``. Ops go to the live stream at once and, when an attempt
ends, into a ``RecordingBook`` as one unit; saving replays the book into a fresh stream
with a file sink, so a save taken while an attempt runs holds every completed attempt and
never a half one, and a saved ``.rrd`` is complete because its own stream is closed.
"""

from __future__ import annotations

import json
import os
import tempfile
import threading
import uuid
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from ffinit_core.errors import ConfigError
from ffinit_core.init.records import (
    Failure,
    InitResult,
    LinearSystem,
    RansacResult,
    Regions,
    Samples,
    Truth,
    Window,
)
from layouts.blueprints import APPLICATION_ID

#: The entity tree (docs/app.md). ``{i}`` is the keyframe index, ``{stage}`` a stage name.
ENTITY_PATHS = (
    "world/points/all",
    "world/points/sampled",
    "world/points/regions",
    "world/scale_grid",
    "world/gravity/linear",
    "world/gravity/refined",
    "world/gravity/truth",
    "world/keyframes/estimate/kf{i}",
    "world/keyframes/truth/kf{i}",
    "camera/kf{i}/image",
    "camera/kf{i}/samples",
    "camera/kf{i}/tracks",
    "diagnostics/failure",
    "diagnostics/errors/gravity_deg/linear",
    "diagnostics/errors/gravity_deg/refined",
    "diagnostics/errors/velocity_mps/linear",
    "diagnostics/errors/velocity_mps/refined",
    "diagnostics/errors/scale_pct/linear",
    "diagnostics/errors/scale_pct/refined",
    "diagnostics/timing_ms/{stage}",
    "diagnostics/singular_values",
    "diagnostics/inlier_ratio",
    "diagnostics/params",
    "diagnostics/params_text",
    "diagnostics/requests",
    "world/compare/{method}",
    "diagnostics/compare/{method}/{metric}",
    "overview/outcome",
    "overview/gravity_deg",
    "overview/success",
)

CLASS_INLIER, CLASS_OUTLIER = 0, 1
GREEN, RED, BLUE, GREY = (40, 200, 60), (230, 40, 40), (40, 110, 240), (150, 150, 150)
GRAVITY_COLORS = {"linear": (255, 160, 0), "refined": BLUE, "truth": GREEN}
METHOD_COLORS = {"ff": BLUE, "sc": (200, 60, 200), "dongsi": (255, 160, 0)}
ERROR_KEYS = ("gravity_deg", "velocity_mps", "scale_pct")
FRUSTUM_DEPTH_M = 0.15
GRAVITY_ARROW_M = 1.0


def palette(n: int) -> np.ndarray:
    """n distinct RGB colours (uint8 [n,3]) from an HSV wheel; region and frame colours."""
    import colorsys

    return np.array(
        [[int(255 * c) for c in colorsys.hsv_to_rgb(k / max(n, 1), 0.75, 0.95)] for k in range(n)],
        dtype=np.uint8,
    ).reshape(n, 3)


def gravity_aligned_rotation(g_I0: np.ndarray) -> np.ndarray:
    """R_G_I0 with R_G_I0 g_I0 = [0, 0, |g|] by Gram-Schmidt (yaw is free, as in the paper)."""
    z = np.asarray(g_I0, float) / np.linalg.norm(g_I0)
    e = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = e - z * (e @ z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=0)  # rows: the G axes expressed in I0


@dataclass
class LogOp:
    """One log call: entity path, archetype, static flag and the timeline values it used."""

    path: str
    archetype: Any
    static: bool = False
    times: tuple[tuple[str, str, float | int], ...] = ()


@dataclass
class RecordingBook:
    """Thread-safe store of committed log ops (static setup + whole attempts), for saving."""

    application_id: str = APPLICATION_ID
    recording_id: str = field(default_factory=lambda: str(uuid.uuid4()))
    _groups: list[list[LogOp]] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def commit(self, ops: list[LogOp]) -> None:
        """Add one unit (an attempt, or static setup) atomically with respect to ``save``."""
        if ops:
            with self._lock:
                self._groups.append(list(ops))

    def snapshot(self) -> list[LogOp]:
        with self._lock:
            return [op for group in self._groups for op in group]

    def __len__(self) -> int:
        with self._lock:
            return len(self._groups)

    def save(self, path: Path | str, force: bool = False, blueprint: Any = None) -> Path:
        """Replay every committed op into ``path`` (temporary file, renamed once closed)."""
        target = Path(path)
        if target.exists() and not force:
            raise ConfigError("record", str(target), "a file that does not exist yet (or --force)")
        ops = self.snapshot()
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
        os.close(fd)
        try:
            rec = new_stream(self.recording_id, self.application_id)
            rec.save(tmp, default_blueprint=blueprint)
            target_stream = StreamTarget(rec)
            for op in ops:
                target_stream.apply(op)
            rec.flush()
            rec.disconnect()  # closes the file sink: the .rrd is complete only now
            os.chmod(tmp, 0o644)
            os.replace(tmp, target)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        return target


def new_stream(recording_id: str | None = None, application_id: str = APPLICATION_ID):
    """A RecordingStream with only the ``attempt`` and ``sensor_time`` timelines."""
    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    return rec


class StreamTarget:
    """Applies LogOps to one RecordingStream; the lock makes thread-local time state safe."""

    def __init__(self, rec: rr.RecordingStream):
        self.rec = rec
        self._lock = threading.Lock()

    def apply(self, op: LogOp) -> None:
        with self._lock:
            self.rec.reset_time()
            for name, kind, value in op.times:
                if kind == "sequence":
                    self.rec.set_time(name, sequence=int(value))
                else:
                    self.rec.set_time(name, duration=float(value))
            self.rec.log(op.path, op.archetype, static=op.static)


class RerunSink:
    """Pipeline observer logging each stage to a live stream and (optionally) a book.

    sequence gives the calibration (R_I_C, p_I_C) and t0; grid the model-grid camera
    (``.K``, ``.width``, ``.height``) for the frusta; both optional (tests, unknown data).
    """

    def __init__(
        self,
        rec: rr.RecordingStream | None = None,
        *,
        sequence: Any = None,
        grid: Any = None,
        book: RecordingBook | None = None,
        points_stride: int = 8,
        jpeg_quality: int = 85,
    ):
        self.target = StreamTarget(rec) if rec is not None else None
        self.sequence = sequence
        self.grid = grid
        self.book = book
        self.points_stride = points_stride
        self.jpeg_quality = jpeg_quality
        self._ops: list[LogOp] = []
        self._times: tuple = ()
        self._records: dict[str, Any] = {}
        self.attempt = -1
        self.request_count = 0
        self.last_scene: AttemptScene | None = None
        self._log_static()

    # ----------------------------------------------------------------- plumbing
    def _emit(self, path: str, archetype: Any, static: bool = False, commit: bool = False) -> None:
        op = LogOp(path, archetype, static, () if static else self._times)
        if self.target is not None:
            self.target.apply(op)
        if commit:
            if self.book is not None:
                self.book.commit([op])
        else:
            self._ops.append(op)

    def _log_static(self) -> None:
        self._emit("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True, commit=True)
        classes = rr.AnnotationContext(
            [(CLASS_INLIER, "inlier", GREEN), (CLASS_OUTLIER, "outlier", RED)]
        )
        for path in ("world/points/sampled", "camera"):
            self._emit(path, classes, static=True, commit=True)

    def sensor_time_s(self, t_ns: int) -> float:
        t0 = self.sequence.t0_ns if self.sequence is not None else 0
        return (int(t_ns) - int(t0)) / 1e9

    @property
    def R_I_C(self) -> np.ndarray:
        return self.sequence.calib.R_I_C if self.sequence is not None else np.eye(3)

    @property
    def p_I_C(self) -> np.ndarray:
        return self.sequence.calib.p_I_C if self.sequence is not None else np.zeros(3)

    # ----------------------------------------------------------------- attempt life cycle
    def begin_attempt(self, attempt: int, t_new_ns: int, params: dict[str, Any]) -> None:
        """Start attempt ``attempt`` (the ``attempt`` timeline) and log its parameters."""
        self.attempt = int(attempt)
        self._ops = []
        self._records = {}
        self._times = (
            ("attempt", "sequence", self.attempt),
            ("sensor_time", "duration", self.sensor_time_s(t_new_ns)),
        )
        for root in ("world", "camera"):  # nothing of the previous attempt stays visible
            self._emit(root, rr.Clear(recursive=True))
        text = json.dumps(_jsonable(params), sort_keys=True)
        self._emit(
            "diagnostics/params",
            rr.AnyValues(attempt_index=self.attempt, t_new_ns=int(t_new_ns), params_json=text),
        )
        lines = [f"# attempt {self.attempt}", "", "| parameter | value |", "|---|---|"]
        lines += [f"| {k} | {v} |" for k, v in sorted(_jsonable(params).items())]
        self._emit(
            "diagnostics/params_text", rr.TextDocument("\n".join(lines), media_type="text/markdown")
        )

    def end_attempt(self) -> None:
        """Commit the attempt's ops to the book as one unit."""
        if self.book is not None:
            self.book.commit(self._ops)
        self._ops = []

    def log_request(self, request_id: int, params: dict[str, Any], status: str) -> None:
        """Every parameter change the panel received (ran or dropped as stale)."""
        self.request_count += 1
        op = LogOp(
            "diagnostics/requests",
            rr.AnyValues(
                request_id=int(request_id),
                status=status,
                params_json=json.dumps(_jsonable(params), sort_keys=True),
            ),
            False,
            (("request", "sequence", int(request_id)),),
        )
        if self.target is not None:
            self.target.apply(op)
        if self.book is not None:
            self.book.commit([op])

    def log_exception(self, exc: BaseException) -> None:
        """An attempt raised: show it like a failure of category ``error``."""
        self._log_failure(
            Failure("error", f"error.{type(exc).__name__}", f"{type(exc).__name__}: {exc}")
        )

    # ----------------------------------------------------------------- observer
    def on_stage(self, stage: str, record: Any) -> None:
        self._records[stage] = record
        if stage == "window" and isinstance(record, Window):
            self._log_images(record)
        elif stage == "linear_system" and isinstance(record, LinearSystem):
            self._emit(
                "diagnostics/singular_values", rr.BarChart(np.asarray(record.singular_values))
            )
        elif stage == "ransac" and isinstance(record, RansacResult):
            self._emit("diagnostics/inlier_ratio", rr.Scalars(float(record.inlier_ratio)))
        elif stage == "tracks" and hasattr(record, "pixels") and hasattr(record, "valid"):
            self._log_tracks(record)
        elif stage == "result" and isinstance(record, InitResult):
            self._log_result(record)

    # ----------------------------------------------------------------- per kind of data
    def _log_tracks(self, tracks: Any) -> None:
        """KLT tracks (sc, dongsi): pixels [tracks, keyframes, 2], valid [tracks, keyframes]."""
        pixels, valid = np.asarray(tracks.pixels, float), np.asarray(tracks.valid, bool)
        colors = palette(16)[np.arange(pixels.shape[0]) % 16]
        for i in range(pixels.shape[1]):
            sel = valid[:, i]
            self._emit(
                f"camera/kf{i}/tracks",
                rr.Points2D(pixels[sel, i], colors=colors[sel], radii=1.5),
            )

    def _log_images(self, window: Window) -> None:
        if window.images is None:
            return
        for i, img in enumerate(window.images):
            image = rr.Image(np.ascontiguousarray(img), color_model="L")
            if self.jpeg_quality:
                image = image.compress(self.jpeg_quality)
            self._emit(f"camera/kf{i}/image", image)

    def _log_result(self, result: InitResult) -> None:
        scene = attempt_scene(result, self._records, self.R_I_C, self.p_I_C, self.points_stride)
        self.last_scene = scene
        if scene.sampled is not None:
            class_ids = np.where(scene.inlier, CLASS_INLIER, CLASS_OUTLIER).astype(np.uint16)
            self._emit(
                "world/points/sampled", rr.Points3D(scene.sampled, class_ids=class_ids, radii=0.01)
            )
            if scene.region_index is not None:
                colors = palette(scene.n_regions)[scene.region_index]
                self._emit(
                    "world/points/regions",
                    rr.Points3D(scene.sampled[scene.inlier], colors=colors, radii=0.012),
                )
            samples: Samples = self._records["samples"]
            for i in range(scene.n_keyframes):
                sel = np.asarray(samples.frame) == i
                self._emit(
                    f"camera/kf{i}/samples",
                    rr.Points2D(
                        np.asarray(samples.pixel)[sel],
                        class_ids=class_ids[sel],
                        radii=2.0,
                        show_labels=False,
                    ),
                )
        if scene.points_all is not None:
            colors = palette(max(scene.n_keyframes, 1))[scene.points_all_frame]
            self._emit(
                "world/points/all", rr.Points3D(scene.points_all, colors=colors, radii=0.005)
            )
        if scene.grid_strips is not None:
            self._emit(
                "world/scale_grid",
                rr.LineStrips3D(
                    scene.grid_strips,
                    labels=scene.grid_labels,
                    colors=GREY,
                    radii=0.004,
                    show_labels=True,
                ),
            )
        for name, vec in scene.gravity.items():
            v = np.zeros((0, 3)) if vec is None else vec[None]
            self._emit(
                f"world/gravity/{name}",
                rr.Arrows3D(
                    origins=np.zeros_like(v),
                    vectors=v,
                    colors=GRAVITY_COLORS[name],
                    labels=[name] * len(v),
                    radii=0.01,
                ),
            )
        for which, (R_W_C, p_W_C) in scene.cameras.items():
            self._log_frusta(which, R_W_C, p_W_C, BLUE if which == "estimate" else GREEN)
        self._log_errors(result.errors)
        for stage, ms in (result.timing_ms or {}).items():
            if ms is not None:
                self._emit(f"diagnostics/timing_ms/{stage}", rr.Scalars(float(ms)))
        self._log_failure(result.failure)

    def _log_frusta(self, which: str, R_W_C: np.ndarray, p_W_C: np.ndarray, color) -> None:
        K, width, height = self._grid_camera()
        for i in range(R_W_C.shape[0]):
            path = f"world/keyframes/{which}/kf{i}"
            self._emit(path, rr.Transform3D(translation=p_W_C[i], mat3x3=R_W_C[i]))
            self._emit(
                path,
                rr.Pinhole(
                    image_from_camera=K,
                    resolution=[width, height],
                    image_plane_distance=FRUSTUM_DEPTH_M,
                    color=color,
                    camera_xyz=rr.ViewCoordinates.RDF,
                ),
            )

    def _grid_camera(self) -> tuple[np.ndarray, int, int]:
        if self.grid is not None:
            return np.asarray(self.grid.K, float), int(self.grid.width), int(self.grid.height)
        window = self._records.get("window")
        h, w = (
            (window.images.shape[1:3])
            if window is not None and window.images is not None
            else (392, 518)
        )
        f = 0.6 * w
        return np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1]]), int(w), int(h)

    def _log_errors(self, errors: dict) -> None:
        for key in ERROR_KEYS:
            for stage in ("linear", "refined"):
                value = (errors or {}).get(f"{key}_{stage}")
                if value is not None and np.isfinite(value):
                    self._emit(f"diagnostics/errors/{key}/{stage}", rr.Scalars(float(value)))

    def _log_failure(self, failure: Failure | None) -> None:
        if failure is None:
            self._emit(
                "diagnostics/failure", rr.TextLog(f"attempt {self.attempt}: success", level="INFO")
            )
            return
        text = f"attempt {self.attempt}: [{failure.category}] {failure.reason}: {failure.message}"
        if failure.measured is not None and failure.threshold is not None:
            text += f" (measured {failure.measured:.4g}, threshold {failure.threshold:.4g})"
        self._emit(
            "diagnostics/failure",
            rr.TextLog(text, level="ERROR" if failure.category == "error" else "WARN"),
        )

    # ----------------------------------------------------------------- compare and overview
    def log_compare(self, results: dict[str, InitResult]) -> None:
        """FF, SC and Dong-Si on the same window: their gravity arrows, errors and timings."""
        arrows = compare_gravity(results)
        for method, res in results.items():
            vec = np.zeros((0, 3)) if arrows[method] is None else arrows[method][None]
            self._emit(
                f"world/compare/{method}",
                rr.Arrows3D(
                    origins=np.zeros_like(vec),
                    vectors=vec,
                    labels=[method] * len(vec),
                    colors=METHOD_COLORS.get(method, GREY),
                    radii=0.01,
                ),
            )
            stage = "refined" if res.refined is not None else "linear"
            for key in ERROR_KEYS:
                value = (res.errors or {}).get(f"{key}_{stage}")
                if value is not None:
                    self._emit(f"diagnostics/compare/{method}/{key}", rr.Scalars(float(value)))
            total = (res.timing_ms or {}).get("total")
            if total is not None:
                self._emit(f"diagnostics/compare/{method}/total_ms", rr.Scalars(float(total)))

    def log_overview_entry(
        self, t_new_ns: int, outcome: str, reason: str, gravity_deg: float | None
    ) -> None:
        """One window of the sequence overview, on ``sensor_time`` only."""
        times = (("sensor_time", "duration", self.sensor_time_s(t_new_ns)),)
        ops = [
            LogOp(
                "overview/outcome",
                rr.TextLog(
                    f"{outcome}: {reason}", level="INFO" if outcome == "success" else "WARN"
                ),
                False,
                times,
            ),
            LogOp(
                "overview/success", rr.Scalars(1.0 if outcome == "success" else 0.0), False, times
            ),
        ]
        if gravity_deg is not None and np.isfinite(gravity_deg):
            ops.append(LogOp("overview/gravity_deg", rr.Scalars(float(gravity_deg)), False, times))
        for op in ops:
            if self.target is not None:
                self.target.apply(op)
        if self.book is not None:
            self.book.commit(ops)


@dataclass
class AttemptScene:
    """The geometry of one attempt in the display frame W (see the module docstring).

    sampled [M,3] with inlier [M]; region_index [inliers] into n_regions colours;
    points_all [P,3] with points_all_frame [P]; grid_strips [n*n] closed 5-point outlines
    with grid_labels; gravity {linear, refined, truth}: -g/|g| in W (1 m) or None;
    cameras {estimate, truth}: (R_W_C [N,3,3], p_W_C [N,3]).
    """

    R_W_I0: np.ndarray
    scale: float
    n_keyframes: int = 0
    sampled: np.ndarray | None = None
    inlier: np.ndarray | None = None
    region_index: np.ndarray | None = None
    n_regions: int = 0
    points_all: np.ndarray | None = None
    points_all_frame: np.ndarray | None = None
    grid_strips: list[np.ndarray] | None = None
    grid_labels: list[str] | None = None
    gravity: dict[str, np.ndarray | None] = field(default_factory=dict)
    cameras: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)


def display_frame(result: InitResult) -> tuple[np.ndarray, float]:
    """R_W_I0 and the scale that makes predicted points metric: refined, else linear, else
    the truth (gravity-aligned by Gram-Schmidt), else identity and 1."""
    est = result.refined or result.linear
    truth = result.truth
    if est is not None and est.R_G_Ii is not None:
        R = np.asarray(est.R_G_Ii[0], float)
    elif truth is not None:
        R = gravity_aligned_rotation(truth.g_I0)
    else:
        R = np.eye(3)
    if result.refined is not None:
        s = result.refined.scale
    elif result.linear is not None:
        s = result.linear.scale
    elif truth is not None and truth.scale is not None:
        s = truth.scale
    else:
        s = 1.0
    return R, float(s)


def to_world(points_C0, R_W_I0, scale, R_I_C, p_I_C) -> np.ndarray:
    """p_W = R_W_I0 (s R_I_C p̄ + p_I_C): predicted C0 points, metric, in W."""
    p_I0 = scale * np.asarray(points_C0, float) @ np.asarray(R_I_C).T + np.asarray(p_I_C)
    return p_I0 @ R_W_I0.T


def _down(g_I0, R_W_I0) -> np.ndarray | None:
    if g_I0 is None:
        return None
    return -GRAVITY_ARROW_M * R_W_I0 @ np.asarray(g_I0, float) / np.linalg.norm(g_I0)


def attempt_scene(result: InitResult, records: dict[str, Any], R_I_C, p_I_C, stride: int = 8):
    """Everything 3D of an attempt (for Rerun and the viser scene alike)."""
    R_W_I0, scale = display_frame(result)
    window = result.window or records.get("window")
    scene = AttemptScene(R_W_I0, scale, len(window.t_ns) if window is not None else 0)
    samples: Samples | None = records.get("samples")
    ransac: RansacResult | None = records.get("ransac")
    regions: Regions | None = records.get("regions")
    if samples is not None:
        scene.sampled = to_world(samples.points_C0, R_W_I0, scale, R_I_C, p_I_C)
        scene.inlier = (
            np.asarray(ransac.inlier_mask, bool)
            if ransac is not None
            else np.ones(len(samples), bool)
        )
        if regions is not None and len(regions.index) == int(scene.inlier.sum()):
            scene.region_index = np.asarray(regions.index, int)
            scene.n_regions = int(regions.n) ** 2
    prediction = records.get("prediction")
    if prediction is not None:
        k = max(1, int(stride))
        pts = np.asarray(prediction.points_C0)[:, ::k, ::k]
        conf = np.asarray(prediction.conf)[:, ::k, ::k]
        frame = np.broadcast_to(np.arange(pts.shape[0])[:, None, None], conf.shape)
        valid = (conf > 0) & np.all(np.isfinite(pts), axis=-1)
        scene.points_all = to_world(pts[valid], R_W_I0, scale, R_I_C, p_I_C)
        scene.points_all_frame = frame[valid]
        scene.n_keyframes = max(scene.n_keyframes, pts.shape[0])
    if regions is not None:
        scene.grid_strips, scene.grid_labels = _scale_grid(
            regions, result, R_W_I0, scale, R_I_C, p_I_C
        )
    scene.gravity = {
        "linear": _down(result.linear.g_I0 if result.linear is not None else None, R_W_I0),
        "refined": _down(result.refined.g_I0 if result.refined is not None else None, R_W_I0),
        "truth": _down(result.truth.g_I0 if result.truth is not None else None, R_W_I0),
    }
    R_I_C, p_I_C = np.asarray(R_I_C, float), np.asarray(p_I_C, float)

    def cams(R_W_Ii: np.ndarray, p_W_Ii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return R_W_Ii @ R_I_C, R_W_Ii @ p_I_C + p_W_Ii

    est = result.refined or result.linear
    if est is not None:
        scene.cameras["estimate"] = cams(np.asarray(est.R_G_Ii), np.asarray(est.p_G_Ii))
    truth: Truth | None = result.truth
    if truth is not None and truth.R_G_Ii is not None:
        R_W_G = (
            R_W_I0 @ np.asarray(truth.R_G_Ii[0]).T
        )  # truth seen from I0, placed like the estimate
        R = np.einsum("ab,nbc->nac", R_W_G, np.asarray(truth.R_G_Ii))
        scene.cameras["truth"] = cams(R, np.asarray(truth.p_G_Ii) @ R_W_G.T)
    return scene


def _scale_grid(regions: Regions, result: InitResult, R_W_I0, scale, R_I_C, p_I_C):
    """The n x n region outlines on the principal plane, labelled with their scales."""
    n = int(regions.n)
    (a0, a1), (b0, b1) = np.asarray(regions.bounds, float)
    ea, eb = np.asarray(regions.axes, float)
    c = np.asarray(regions.center, float)
    scales = _region_scales(result, n)
    truth_s = result.truth.scale if result.truth is not None else None
    strips, labels = [], []
    for ia in range(n):  # region index ia * n + ib, as ffinit_core.init.regions assigns it
        for ib in range(n):
            lo_a, hi_a = a0 + (a1 - a0) * ia / n, a0 + (a1 - a0) * (ia + 1) / n
            lo_b, hi_b = b0 + (b1 - b0) * ib / n, b0 + (b1 - b0) * (ib + 1) / n
            corners = [(lo_a, lo_b), (hi_a, lo_b), (hi_a, hi_b), (lo_a, hi_b), (lo_a, lo_b)]
            P_C0 = np.array([c + u * ea + v * eb for u, v in corners])
            strips.append(to_world(P_C0, R_W_I0, scale, R_I_C, p_I_C))
            s = scales[ia * n + ib]
            label = f"s{ia * n + ib}={s:.3f}"
            if truth_s:
                label += f" ({100.0 * (s / truth_s - 1.0):+.1f}%)"
            labels.append(label)
    return strips, labels


def compare_gravity(results: dict[str, InitResult]) -> dict[str, np.ndarray | None]:
    """Each method's gravity (-g, 1 m) in the W of the first method that estimated one."""
    R_W_I0 = np.eye(3)
    for res in results.values():
        if (res.refined or res.linear) is not None:
            R_W_I0 = display_frame(res)[0]
            break
    out = {}
    for method, res in results.items():
        est = res.refined or res.linear
        out[method] = _down(est.g_I0 if est is not None else None, R_W_I0)
    return out


def _region_scales(result: InitResult, n: int) -> np.ndarray:
    if result.refined is not None and len(np.atleast_1d(result.refined.scales)) == n * n:
        return np.asarray(result.refined.scales, float)
    s = result.linear.scale if result.linear is not None else float("nan")
    return np.full(n * n, s)


def _jsonable(values: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for k, v in values.items():
        if isinstance(v, np.generic):
            v = v.item()
        elif isinstance(v, np.ndarray):
            v = v.tolist()
        elif not isinstance(v, (int, float, str, bool, type(None), list, dict)):
            v = str(v)
        out[str(k)] = v
    return out


# --------------------------------------------------------------------- reading back
def read_rrd(path: Path | str) -> dict[str, list[Any]]:
    """Record batches (pyarrow) of every entity of the first recording, keyed by path."""
    from rerun.chunk import RrdReader

    out: dict[str, list[Any]] = defaultdict(list)
    for chunk in RrdReader(str(path)).stream():
        out[str(chunk.entity_path).lstrip("/")].append(chunk.to_record_batch())
    return dict(out)


def read_rrd_bytes(data: bytes) -> dict[str, list[Any]]:
    """Like ``read_rrd`` for the bytes of a memory recording."""
    fd, tmp = tempfile.mkstemp(suffix=".rrd")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        return read_rrd(tmp)
    finally:
        os.unlink(tmp)


def column(batches: list[Any], name: str) -> list[Any]:
    """All rows of one column (e.g. ``"Points3D:positions"``) over an entity's batches."""
    rows: list[Any] = []
    for batch in batches:
        if name in batch.schema.names:
            rows.extend(batch.column(name).to_pylist())
    return rows
