"""Rerun sink: an observer of the initializer that logs every stage under the entity tree.

The paths are an API (``layouts.entities``, docs/app.md): layouts, tests and users' scripts rely
on them. The 3D content is the attempt's ``AttemptScene`` (app/scene.py), built here once
when the result arrives and kept (``scene_for``) so the viser panel draws the same object.
The checks, their evidence (app/evidence.py) and a title saying which attempt, window and
time the views show are logged with every attempt.

The stream under it (app/rerun_stream.py: the two timelines, every log call a ``LogOp`` to
the live stream and the ``RecordingBook``, an attempt one unit, the entities an attempt no
longer logs emptied) is the base class; this module is what each stage logs.

Static data is logged once: view coordinates and the annotation context on ``world``, and
each keyframe's Pinhole (its intrinsics; the frustum size is logged per attempt). A keyframe
without a pose this time keeps its entity with a frustum too small to see (no ``Clear``).
"""

from __future__ import annotations

import json
import zlib
from typing import Any

import cv2
import numpy as np
import rerun as rr

from app.check_table import checks_markdown
from app.evidence import evidence_plots, fmt, layout, legend_markdown
from app.recording import LogOp
from app.rerun_stream import CLASS_INLIER, CLASS_OUTLIER, MAIN, AttemptStream
from app.scene import (
    ALIGNED_COLOR,
    BLUE,
    GRAVITY_COLORS,
    GREEN,
    GREY,
    METHOD_COLORS,
    AttemptScene,
    attempt_scene,
    compare_gravity,
    palette,
    track_paths,
    track_text,
)
from ffinit_core.init.records import (
    Failure,
    InitResult,
    LinearSystem,
    RansacResult,
    Window,
)
from layouts import entities as E

FRUSTUM_DEPTH_M = 0.15
#: The frustum of a keyframe without a pose in this attempt (kept, not cleared: see above).
HIDDEN_DEPTH_M = 1e-4
#: Scale labels are drawn for grids up to this n; beyond, they show on hover (n = 5 gives 25
#: labels over one plane, which overlap) and the panel lists the scales.
MAX_LABELLED_GRID = 3


class RerunSink(AttemptStream):
    """Pipeline observer logging each stage to a live stream and (optionally) a book
    (app/rerun_stream.py: the constructor's arguments, the attempt life cycle)."""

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
            self._emit(E.SINGULAR_VALUES, rr.BarChart(np.asarray(record.singular_values)))
        elif stage == "ransac" and isinstance(record, RansacResult):
            self._emit(E.INLIER_RATIO, rr.Scalars(float(record.inlier_ratio)))
        elif stage == "tracks" and hasattr(record, "pixels") and hasattr(record, "valid"):
            self._log_tracks(record)
        elif stage == "frame_tracks" and hasattr(record, "uv"):
            self._log_frame_tracks(record)
        elif stage == "pose_selection" and hasattr(record, "t_ns"):
            self._log_pose_selection(record)
        elif stage == "depth_priors" and hasattr(record, "depth"):
            self._log_depth_priors(record)
        elif stage in ("depth_affine", "depth_affine_refined") and hasattr(record, "a"):
            self._log_depth_affine(record)
        elif stage == "result" and isinstance(record, InitResult):
            self._log_result(record)

    # ----------------------------------------------------------------- per kind of data
    def _log_tracks(self, tracks: Any) -> None:
        """KLT tracks (sc): pixels [tracks, keyframes, 2], valid [tracks, keyframes]."""
        pixels, valid = np.asarray(tracks.pixels, float), np.asarray(tracks.valid, bool)
        colors = palette(16)[np.arange(pixels.shape[0]) % 16]
        for i in range(pixels.shape[1]):
            sel = valid[:, i]
            self._emit(
                E.TRACKS.format(i=i),
                rr.Points2D(self._shown_px(pixels[sel, i]), colors=colors[sel], radii=1.5),
            )

    def _window_keyframes(self) -> np.ndarray | None:
        """Frame indices of the keyframes whose images this attempt logged."""
        window = self._records.get("window")
        return None if window is None else np.asarray(window.frame_index)

    def _shown_px(self, px: np.ndarray) -> np.ndarray:
        """Model-grid pixels -> pixels of the logged image (``image_scale``)."""
        return np.asarray(px, float) * self.image_scale

    def _grid_pixels(self, uv: np.ndarray) -> np.ndarray | None:
        """Normalized coordinates [...,2] -> model-grid pixels (None without a grid)."""
        if self.grid is None:
            return None
        K = np.asarray(self.grid.K, float)
        return np.stack([K[0, 0] * uv[..., 0] + K[0, 2], K[1, 1] * uv[..., 1] + K[1, 2]], -1)

    def _log_frame_tracks(self, tracks: Any) -> None:
        """The continuous tracker's features (baselines) seen in each keyframe, on its image
        (model-grid pixels of their rays; one colour per feature id)."""
        kf = self._window_keyframes()
        if kf is None:
            return
        cols = np.searchsorted(tracks.frame_index, kf)
        ok = (cols < len(tracks.frame_index)) & (
            tracks.frame_index[np.minimum(cols, len(tracks.frame_index) - 1)] == kf
        )
        px = self._grid_pixels(np.asarray(tracks.uv, float))
        if px is None:
            return
        colors = palette(16)[np.asarray(tracks.ids) % 16]
        for i in np.flatnonzero(ok):
            sel = np.all(np.isfinite(px[:, cols[i]]), axis=1)
            self._emit(
                E.FRAME_TRACKS.format(i=int(i)),
                rr.Points2D(self._shown_px(px[sel, cols[i]]), colors=colors[sel], radii=1.5),
            )

    def _log_pose_selection(self, sel: Any) -> None:
        """Dong-Si's pose times and features (OpenVINS's selection rule), as text."""
        window = self._records.get("window")
        t0 = int(window.t_start_ns) if window is not None else int(sel.t_ns[0])
        times = ", ".join(f"{(int(t) - t0) / 1e9:.2f}" for t in sel.t_ns)
        text = (
            f"# Dong-Si poses\n\n{len(sel.t_ns)} poses at {times} s after the window start; "
            f"{len(sel.features)} features with >= {sel.min_meas} observations at them; "
            f"rotation over the poses {sel.rotation_deg:.1f} deg"
        )
        self._emit(E.POSE_SELECTION, rr.TextDocument(text, media_type="text/markdown"))

    def _log_depth_priors(self, priors: Any) -> None:
        """The model's depth at the tracked features of each keyframe, coloured near (blue)
        to far (red) over the attempt's depth range; labels give the depth."""
        depth = np.asarray(priors.depth, float)
        if depth.size == 0:
            return
        lo, hi = np.quantile(depth, [0.02, 0.98])
        x = np.clip((depth - lo) / max(hi - lo, 1e-9), 0.0, 1.0)
        colors = np.stack([255 * x, 60 * np.ones_like(x), 255 * (1 - x)], -1).astype(np.uint8)
        for i in np.unique(priors.frame):
            sel = priors.frame == i
            self._emit(
                E.DEPTH_PRIORS.format(i=int(i)),
                rr.Points2D(
                    self._shown_px(np.asarray(priors.pixel, float)[sel]),
                    colors=colors[sel],
                    radii=2.5,
                    labels=[f"{d:.2f}" for d in depth[sel]],
                    show_labels=False,
                ),
            )

    def _log_depth_affine(self, aff: Any) -> None:
        """The per-keyframe depth affine z = a d + b (dep_ab; dep_const has b = 0): one bar
        per keyframe (NaN where a keyframe has no pair), closed form and refined."""
        window = self._records.get("window")
        n = len(window.t_ns) if window is not None else int(np.max(aff.frame, initial=-1)) + 1
        for name, values in (("scale", aff.a), ("shift", aff.b)):
            bars = np.full(n, np.nan)
            bars[np.asarray(aff.frame, int)] = np.asarray(values, float)
            path = E.DEPTH_AFFINE.format(estimate=aff.stage, affine=name)
            self._emit(path, rr.BarChart(bars))

    def _log_images(self, window: Window) -> None:
        """The keyframe images at the display scale as JPEG (rr.EncodedImage), each under
        its camera's Pinhole (created here if this is the first attempt with that many
        keyframes, so no image is ever without its pinhole ancestor); an image with the
        same pixels as the one its entity shows is not sent again."""
        images = window.keyframe_images()  # the display reads them: loaded here if not yet
        if not isinstance(images, np.ndarray):
            return
        for i, img in enumerate(images):
            self._ensure_pinhole("estimate", i, img.shape[:2])
            key = (img.shape, zlib.crc32(np.ascontiguousarray(img)), self.image_scale)
            self._emit_delta(E.IMAGE.format(i=i), key, lambda img=img: self._encoded(img))
        self._keyframes["estimate"] = max(self._keyframes["estimate"], len(images))

    def _encoded(self, img: np.ndarray) -> Any:
        h, w = img.shape[:2]
        size = (max(1, round(w * self.image_scale)), max(1, round(h * self.image_scale)))
        small = img if size == (w, h) else cv2.resize(img, size, interpolation=cv2.INTER_AREA)
        ok, jpeg = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
            return rr.Image(np.ascontiguousarray(small), color_model="L")
        return rr.EncodedImage(contents=jpeg.tobytes(), media_type="image/jpeg")

    def _log_result(self, result: InitResult) -> None:
        scene = attempt_scene(result, self._records, self.R_I_C, self.p_I_C, self.points_stride)
        self._records = {}  # the scene holds what is drawn; the point maps can go
        if self._timeline == MAIN:
            self._scene = (self.attempt, scene)
        self._log_title(result)
        self.log_scene(scene)
        self._log_errors(result.errors)
        for stage, ms in (result.timing_ms or {}).items():
            if ms is not None:
                self._emit(E.TIMING.format(stage=stage), rr.Scalars(float(ms)))
        self._log_checks(result)
        self._log_evidence(result)
        self._log_failure(result.failure)

    def _log_title(self, result: InitResult) -> None:
        """``diagnostics/attempt``: which attempt, window and time every view shows."""
        f = result.failure
        verdict = "SUCCESS" if f is None else f"FAILED · {f.category} · {f.reason}"
        text = f"## {self._head}\n\n{result.method} · {result.model} · **{verdict}**"
        self._emit(E.ATTEMPT, rr.TextDocument(text, media_type="text/markdown"))

    def _log_checks(self, result: InitResult) -> None:
        """The checks table (markdown + machine-readable JSON) and each check's room."""
        doc = f"### checks · {self._head}\n\n{checks_markdown(result.checks)}\n\n"
        doc += legend_markdown()
        data = json.dumps([c.to_dict() for c in result.checks])
        self._emit(E.CHECKS, rr.TextDocument(doc, media_type="text/markdown"))
        self._emit(E.CHECKS, rr.AnyValues(attempt_index=self.attempt, checks_json=data))
        seen = set()
        for c in result.checks:
            slack = c.slack
            if c.name in seen or slack is None or not np.isfinite(slack):
                continue
            seen.add(c.name)
            self._emit(E.MARGIN.format(check=c.name), rr.Scalars(100.0 * float(slack)))

    def _log_evidence(self, result: InitResult) -> None:
        """Every evidence plot as 2D line strips and labels in its pixel box."""
        for plot in evidence_plots(result):
            geo = layout(plot, f"{self._head} · ")
            category, name = plot.key.split("/", 1)
            path = E.EVIDENCE.format(category=category, plot=name)
            self._emit(
                path,
                rr.LineStrips2D(
                    [pts for pts, _, _ in geo.strips],
                    colors=[rgb for _, rgb, _ in geo.strips],
                    radii=[0.5 * w for _, _, w in geo.strips],
                ),
            )
            self._emit(
                path,
                rr.Points2D(
                    [(x + 3.0 * len(t), y - 3.0) for x, y, t, _ in geo.texts],
                    labels=[t for _, _, t, _ in geo.texts],
                    colors=[rgb for _, _, _, rgb in geo.texts],
                    radii=0.01,
                    show_labels=True,
                ),
            )

    def log_scene(self, scene: AttemptScene) -> None:
        """The attempt's 3D scene and its 2D samples (under the current attempt's times)."""
        if scene.sampled is not None:
            class_ids = np.where(scene.inlier, CLASS_INLIER, CLASS_OUTLIER).astype(np.uint16)
            self._emit(
                E.POINTS_SAMPLED, rr.Points3D(scene.sampled, class_ids=class_ids, radii=0.01)
            )
            if scene.region_index is not None:
                colors = palette(scene.n_regions)[scene.region_index]
                self._emit(
                    E.POINTS_REGIONS,
                    rr.Points3D(scene.sampled[scene.inlier], colors=colors, radii=0.012),
                )
            for i in range(scene.n_keyframes):
                sel = scene.sample_frame == i
                self._emit(
                    E.SAMPLES_2D.format(i=i),
                    rr.Points2D(
                        self._shown_px(scene.sample_pixel[sel]),
                        class_ids=class_ids[sel],
                        radii=2.0,
                        show_labels=False,
                    ),
                )
        if scene.points_all is not None:
            keep = thinned(len(scene.points_all), self.max_points)
            colors = palette(max(scene.n_keyframes, 1))[scene.points_all_frame[keep]]
            self._emit(
                E.POINTS_ALL,
                rr.Points3D(scene.points_all[keep].astype(np.float32), colors=colors, radii=0.008),
            )
        if scene.grid_strips is not None:
            n = int(round(len(scene.grid_strips) ** 0.5))
            self._emit(
                E.SCALE_GRID,
                rr.LineStrips3D(
                    scene.grid_strips,
                    labels=scene.grid_labels,
                    colors=GREY,
                    radii=0.004,
                    show_labels=n <= MAX_LABELLED_GRID,
                ),
            )
        for name, vec in scene.gravity.items():
            if vec is None:
                continue  # not estimated: the entity is emptied at the end of the attempt
            self._emit(
                E.GRAVITY.format(gravity=name),
                rr.Arrows3D(
                    origins=np.zeros((1, 3)),
                    vectors=vec[None],
                    colors=GRAVITY_COLORS[name],
                    labels=[name],
                    radii=0.01,
                ),
            )
        if scene.aligned is not None:
            self._emit(
                E.ALIGNED_TRAJECTORY,
                rr.LineStrips3D(
                    [scene.aligned], colors=ALIGNED_COLOR, radii=0.006, labels=["LC aligned"]
                ),  # fmt: skip
            )
        if scene.truth_path is not None and len(scene.truth_path) > 1:
            self._emit(
                E.TRUTH_PATH,
                rr.LineStrips3D([scene.truth_path], colors=GREEN, radii=0.004, labels=["truth"]),
            )
        for which in E.POSE_SOURCES:
            self._log_frusta(which, scene.cameras.get(which), scene)

    def _log_frusta(self, which: str, cameras, scene: AttemptScene) -> None:
        """Every keyframe entity of ``which`` created so far: its pose and frustum, or (no
        pose this attempt) the identity and a frustum too small to see."""
        n_now = 0 if cameras is None else len(cameras[1])
        n = max(self._keyframes[which], n_now)
        self._keyframes[which] = n
        for i in range(n):
            path = E.KEYFRAME.format(pose=which, i=i)
            self._ensure_pinhole(which, i, scene.image_hw)
            if i < n_now:
                R_W_C, p_W_C = cameras
                pose = rr.Transform3D(translation=p_W_C[i], mat3x3=R_W_C[i])
                depth = FRUSTUM_DEPTH_M
            else:
                pose = rr.Transform3D(translation=np.zeros(3), mat3x3=np.eye(3))
                depth = HIDDEN_DEPTH_M
            self._emit(path, pose)
            self._emit_delta(
                path, depth, lambda d=depth: rr.Pinhole.from_fields(image_plane_distance=d),
                slot=path + "#frustum",
            )  # fmt: skip

    def _ensure_pinhole(self, which: str, i: int, image_hw: Any = None) -> None:
        """The static Pinhole of keyframe ``i`` (logged once, before anything below it)."""
        path = E.KEYFRAME.format(pose=which, i=i)
        if path in self._pinholes:
            return
        self._pinholes.add(path)
        K, width, height = self._grid_camera(image_hw)
        color = BLUE if which == "estimate" else GREEN
        pinhole = rr.Pinhole(
            image_from_camera=K,
            resolution=[width, height],
            camera_xyz=rr.ViewCoordinates.RDF,
            color=color,
        )
        self._emit(path, pinhole, static=True, commit=True)

    def _grid_camera(self, image_hw: Any = None) -> tuple[np.ndarray, int, int]:
        """The model-grid camera at the display scale (the logged images' pixels)."""
        if self.grid is not None:
            K, w, h = np.asarray(self.grid.K, float), int(self.grid.width), int(self.grid.height)
        else:
            h, w = image_hw or (392, 518)
            f = 0.6 * w
            K = np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1]])
        s = self.image_scale
        width, height = max(1, round(w * s)), max(1, round(h * s))
        return np.diag([s, s, 1.0]) @ K, width, height

    def _log_errors(self, errors: dict) -> None:
        for key in E.ERROR_METRICS:
            for stage in E.ESTIMATE_STAGES:
                value = (errors or {}).get(f"{key}_{stage}")
                if value is not None and np.isfinite(value):
                    self._emit(E.ERROR.format(metric=key, estimate=stage), rr.Scalars(float(value)))

    def _log_failure(self, failure: Failure | None) -> None:
        """The outcome log: the whole message, with the attempt, window and time."""
        if failure is None:
            self._emit(E.FAILURE, rr.TextLog(f"{self._head}: success", level="INFO"))
            return
        self._emit(
            E.FAILURE,
            rr.TextLog(
                f"{self._head}: {failure_text(failure)}",
                level="ERROR" if failure.category == "error" else "WARN",
            ),
        )

    # ----------------------------------------------------------------- compare and overview
    def log_compare(self, results: dict[str, InitResult]) -> None:
        """Every method on the same window: their gravity arrows, errors and timings.

        The arrows join the attempt's scene (``scene.compare``), which the panel draws."""
        arrows = compare_gravity(results)
        if self._scene is not None:
            self._scene[1].compare = arrows
        for method, res in results.items():
            if arrows[method] is not None:
                self._emit(
                    E.COMPARE_GRAVITY.format(method=method),
                    rr.Arrows3D(
                        origins=np.zeros((1, 3)),
                        vectors=arrows[method][None],
                        labels=[method],
                        colors=METHOD_COLORS.get(method, GREY),
                        radii=0.01,
                    ),
                )
            stage = "refined" if res.refined is not None else "linear"
            for key in E.ERROR_METRICS:
                value = (res.errors or {}).get(f"{key}_{stage}")
                if value is not None:
                    self._emit(
                        E.COMPARE_METRIC.format(method=method, compare_metric=key),
                        rr.Scalars(float(value)),
                    )
            total = (res.timing_ms or {}).get("total")
            if total is not None:
                self._emit(
                    E.COMPARE_METRIC.format(method=method, compare_metric="total_ms"),
                    rr.Scalars(float(total)),
                )

    def log_track(self, track: Any) -> None:
        """The VIO tracked from this attempt (a track.records.TrackOutcome): its path and the
        truth on it (app.scene.track_paths) in W, the position error of every row on
        ``sensor_time`` (at the attempt's index), and its outcome text."""
        est, truth = track_paths(track)
        ok = np.all(np.isfinite(est), axis=1) & np.all(np.isfinite(truth), axis=1)
        for which, path, color in (("estimate", est, BLUE), ("truth", truth, GREEN)):
            self._emit(
                E.TRACK_PATH.format(pose=which),
                rr.LineStrips3D([path[ok]], colors=color, radii=0.006, labels=[f"track {which}"]),
            )
        attempt_time = self._times[:1]
        for t_ns, err in zip(np.asarray(track.t_ns), np.asarray(track.error_m), strict=True):
            if np.isfinite(err):
                times = (*attempt_time, ("sensor_time", "duration", self.sensor_time_s(t_ns)))
                self._ops.append(LogOp(E.TRACK_ERROR, rr.Scalars(float(err)), False, times))
        self._now.setdefault(E.TRACK_ERROR, set()).add(rr.Scalars)
        self._emit(E.TRACK_OUTCOME, rr.TextLog(track_text(track), level=track_level(track)))


def thinned(n: int, at_most: int) -> np.ndarray:
    """Indices of at most ``at_most`` of ``n`` items, evenly spread (all when fewer)."""
    if n <= at_most:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, at_most).round().astype(int))


def track_level(track: Any) -> str:
    return "INFO" if track.failure is None else "WARN"


def failure_text(failure: Failure) -> str:
    """``[cat] reason: message (measured x, threshold y, margin z)`` with plain numbers."""
    text = f"[{failure.category}] {failure.reason}: {failure.message}"
    if failure.measured is not None and failure.threshold is not None:
        margin = failure.measured - failure.threshold
        text += (
            f" (measured {fmt(failure.measured)}, threshold {fmt(failure.threshold)}, "
            f"margin {'+' if margin > 0 else ''}{fmt(margin)})"
        )
    return text
