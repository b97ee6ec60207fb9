"""The attempt stream under the Rerun sink: every log call is a ``LogOp``; an attempt's ops
are held until it ends, then sent to the live stream together and committed to the
``RecordingBook`` (app/recording.py) as one unit, all at one index of its timeline, so no
two views of the viewer show different attempts.

Timelines: ``attempt`` (sequence, one per attempt the panel shows) with ``sensor_time``
(duration since the sequence's first camera frame, of the attempt's newest frame), and
``why`` (sequence, one per substituted attempt of a "why?", ``begin_why``): the
substitutions never move the ``attempt`` cursor, which the viewer follows.

Per-attempt deltas: an entity whose content is the one this timeline already shows (a
keyframe image of the same pixels, a frustum of the same size) is not logged again. Nothing
of an earlier attempt stays visible, and no ``Clear`` is used (a Clear over a Pinhole's
entity breaks Rerun's transform tree: "does not form the root of a 2D subspace"): every
entity the previous attempt of the timeline logged and this one did not is logged empty
(``Archetype.cleared()``). Requests and the sequence overview are logged outside the
attempts. app/rerun_sink.py is what is logged for each stage.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

import numpy as np
import rerun as rr

from app.recording import LogOp, RecordingBook, StreamTarget
from app.scene import GREEN, RED, AttemptScene
from app.viewer_marker import marker_image
from layouts import entities as E

CLASS_INLIER, CLASS_OUTLIER = 0, 1


#: The timelines of an attempt: the panel's attempts, and the substitutions of its "why?".
MAIN, WHY = "attempt", "why"
#: JPEG quality of the keyframe images (rr.EncodedImage).
JPEG_QUALITY = 70
#: The keyframe images (and the Pinholes and 2D overlays with them) at this share of the
#: model grid's resolution: 518 x 392 -> 259 x 196 px, ~8 kB a JPEG instead of ~28 kB.
IMAGE_SCALE = 0.5
#: At most this many points in ``world/points/all`` (evenly thinned): ~24 kB an attempt
#: (every 8th pixel of room1's five point maps was ~17 000 points, 255 kB).
MAX_POINTS = 2000


class AttemptStream:
    """The live stream and the book of one session's attempts (see the module doc).

    sequence gives the calibration (R_I_C, p_I_C) and t0; grid the model-grid camera
    (``.K``, ``.width``, ``.height``) for the frusta; both optional (tests, unknown data).
    points_stride: every n-th point-map pixel goes to ``world/points/all``, at most
    ``max_points`` of them (evenly thinned beyond). image_scale: the keyframe images' share
    of the model grid (the Pinholes' intrinsics and the 2D overlays follow it).
    marker: log the attempt number as an image (app/viewer_marker.py) after every attempt.
    layout: ``n keyframes -> blueprint``, sent again when the keyframe count changes (the
    image strip has one view per keyframe). live: a viewer takes the stream (each attempt
    is flushed at its end); False for a file.
    """

    def __init__(
        self,
        rec: rr.RecordingStream | None = None,
        *,
        sequence: Any = None,
        grid: Any = None,
        book: RecordingBook | None = None,
        points_stride: int = 8,
        max_points: int = MAX_POINTS,
        jpeg_quality: int = JPEG_QUALITY,
        image_scale: float = IMAGE_SCALE,
        marker: bool = False,
        layout: Callable[[int], Any] | None = None,
        live: bool = True,
    ):
        self.target = StreamTarget(rec) if rec is not None else None
        self.live = live  # flush every attempt at its end (a file batches instead)
        self.sequence = sequence
        self.grid = grid
        self.book = book
        self.points_stride = points_stride
        self.max_points = max_points
        self.jpeg_quality = jpeg_quality
        self.image_scale = float(image_scale)
        self.marker = marker
        self.layout = layout
        self._layout_keyframes = 5  # keyframe views of the layout sent with the stream
        self._ops: list[LogOp] = []
        self._times: tuple = ()
        self._timeline = MAIN
        self._open = False
        self._records: dict[str, Any] = {}  # this attempt's, until its scene is built
        self._scene: tuple[int, AttemptScene] | None = None  # set by the sink's result
        self._head = ""  # "attempt k · window w · t = x s"
        #: per timeline: entity -> archetypes its previous attempt logged (emptied when the
        #: next attempt of the timeline does not log it), and entity -> the key of the
        #: content it shows (a delta: the same key is not logged again)
        self._logged: dict[str, dict[str, set[type]]] = {MAIN: {}, WHY: {}}
        self._shows: dict[str, dict[str, Any]] = {MAIN: {}, WHY: {}}
        self._now: dict[str, set[type]] = {}  # ... what this attempt logged
        self._pinholes: set[str] = set()  # keyframe entities with their static Pinhole
        self._keyframes: dict[str, int] = {"estimate": 0, "truth": 0}  # entities created
        self.attempt = -1
        self.why_count = 0
        self.request_count = 0
        self._log_static()

    # ----------------------------------------------------------------- plumbing
    def _emit(
        self, path: str, archetype: Any, static: bool = False, commit: bool = False,
        track: bool = True,
    ) -> None:  # fmt: skip
        """Log one op. Static or ``commit`` ops go live and into the book at once; an
        attempt's ops are held until ``end_attempt`` (an op outside an attempt goes at
        once). ``track``: remember that this attempt logged the entity (end_attempt empties
        the entities an attempt no longer logs)."""
        op = LogOp(path, archetype, static, () if static else self._times)
        if commit or static or not self._open:
            self._send([op])
            return
        self._ops.append(op)
        if track:
            self._now.setdefault(path, set()).add(type(archetype))

    def _emit_delta(self, path: str, key: Any, make: Callable[[], Any], slot: str = "") -> None:
        """Log ``make()`` on ``path`` unless this timeline already shows content ``key`` there
        (``slot``: which part of the entity, e.g. a Pinhole's frustum size); then the entity
        is kept as it is (counted as logged by this attempt)."""
        shows, logged = self._shows[self._timeline], self._logged[self._timeline]
        slot = slot or path
        if key is not None and shows.get(slot) == (path, key) and path in logged:
            self._now.setdefault(path, set()).update(logged[path])
            return
        self._emit(path, make())
        shows[slot] = (path, key)

    def _send(self, ops: list[LogOp]) -> None:
        """Ops to the live stream (then flushed without waiting) and into the book."""
        if self.target is not None:
            for op in ops:
                self.target.apply(op)
            if self.live:
                self.target.flush()
        if self.book is not None and ops:
            self.book.commit(ops)

    def _log_static(self) -> None:
        classes = rr.AnnotationContext(
            [(CLASS_INLIER, "inlier", GREEN), (CLASS_OUTLIER, "outlier", RED)]
        )
        self._emit(E.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True, commit=True)
        self._emit(E.WORLD, classes, static=True, commit=True)

    def sensor_time_s(self, t_ns: int) -> float:
        t0 = self.sequence.t0_ns if self.sequence is not None else 0
        return (int(t_ns) - int(t0)) / 1e9

    @property
    def R_I_C(self) -> np.ndarray:
        return self.sequence.calib.R_I_C if self.sequence is not None else np.eye(3)

    @property
    def p_I_C(self) -> np.ndarray:
        return self.sequence.calib.p_I_C if self.sequence is not None else np.zeros(3)

    def scene_for(self, attempt: int) -> AttemptScene | None:
        """The scene this sink built and logged for ``attempt`` (only the newest is kept)."""
        if self._scene is not None and self._scene[0] == int(attempt):
            return self._scene[1]
        return None

    # ----------------------------------------------------------------- attempt life cycle
    def begin_attempt(self, attempt: int, t_new_ns: int, params: dict[str, Any]) -> None:
        """Start attempt ``attempt`` (the ``attempt`` timeline) and log its parameters."""
        self.attempt = int(attempt)
        times = (
            (MAIN, "sequence", self.attempt),
            ("sensor_time", "duration", self.sensor_time_s(t_new_ns)),
        )
        window = params.get("window_index")
        where = f" · window {window}" if window is not None else ""
        head = f"attempt {self.attempt}{where} · t = {self.sensor_time_s(t_new_ns):.2f} s"
        self._begin(MAIN, times, head, t_new_ns, params)

    def begin_why(self, of_attempt: int, t_new_ns: int, params: dict[str, Any], label: str) -> int:
        """Start a substituted attempt of a "why?" on the ``why`` timeline (its own index,
        returned; the ``attempt`` cursor stays): titled ``why k · attempt a · window w · t =
        x s · with <label>``, its params carry ``why`` (the label) and ``of_attempt``."""
        index = self.why_count
        self.why_count += 1
        window = params.get("window_index")
        where = f" · window {window}" if window is not None else ""
        head = (f"why {index} · attempt {int(of_attempt)}{where} · "
                f"t = {self.sensor_time_s(t_new_ns):.2f} s · with {label}")  # fmt: skip
        params = {**params, "why": label, "of_attempt": int(of_attempt)}
        self._begin(WHY, ((WHY, "sequence", index),), head, t_new_ns, params, index)
        return index

    def _begin(self, timeline, times, head, t_new_ns, params, index=None) -> None:
        if self._open:  # an attempt left open (an exception between begin and end)
            self.end_attempt()
        self._timeline, self._times, self._head = timeline, times, head
        self._ops, self._records, self._now = [], {}, {}
        if timeline == MAIN:  # a substitution's scene never replaces the shown attempt's
            self._scene = None
        self._open = True
        index = self.attempt if index is None else index
        text = json.dumps(_jsonable(params), sort_keys=True)
        self._emit(
            E.PARAMS, rr.AnyValues(attempt_index=index, t_new_ns=int(t_new_ns), params_json=text)
        )
        lines = [f"# {self._head}", "", "| parameter | value |", "|---|---|"]
        lines += [f"| {k} | {v} |" for k, v in sorted(_jsonable(params).items())]
        self._emit(E.PARAMS_TEXT, rr.TextDocument("\n".join(lines), media_type="text/markdown"))

    def end_attempt(self) -> None:
        """Empty what the previous attempt of the timeline logged and this one did not, log
        the marker, then send the attempt's ops together and commit them as one unit."""
        if not self._open:
            return
        logged, shows = self._logged[self._timeline], self._shows[self._timeline]
        for path in sorted(set(logged) - set(self._now)):
            for slot in [k for k, (p, _) in shows.items() if p == path]:
                del shows[slot]
            for kind in logged[path]:
                if hasattr(kind, "cleared"):
                    self._emit(path, kind.cleared(), track=False)
        if self.marker and self._timeline == MAIN:
            self._emit(E.MARKER, rr.Image(marker_image(self.attempt)), track=False)
        self._relayout()
        ops, self._ops = self._ops, []
        self._open = False
        self._send(ops)
        self._logged[self._timeline] = self._now
        self._now = {}
        self._records = {}

    def _relayout(self) -> None:
        """Send the layout again when this attempt has more or fewer keyframes than its
        image strip has views (a user's layout changes are then replaced)."""
        if self.layout is None or self.target is None or self._timeline != MAIN:
            return
        n = self._keyframes_now()
        if n < 1 or n == self._layout_keyframes:
            return
        self._layout_keyframes = n
        self.target.rec.send_blueprint(self.layout(n), make_active=True, make_default=True)

    def _keyframes_now(self) -> int:
        """Keyframe images this attempt shows (0 when none)."""
        return sum(1 for p in self._now if p.endswith("/image") and "/estimate/" in p)

    def log_request(self, request_id: int, params: dict[str, Any], status: str) -> None:
        """Every parameter change the panel received (ran or dropped as stale)."""
        self.request_count += 1
        op = LogOp(
            E.REQUESTS,
            rr.AnyValues(
                request_id=int(request_id),
                status=status,
                params_json=json.dumps(_jsonable(params), sort_keys=True),
            ),
            False,
            (("request", "sequence", int(request_id)),),
        )
        self._send([op])

    def log_overview_config(self, config_id: str, params: dict[str, Any]) -> None:
        """The options of one overview run (static, under its configuration id)."""
        op = LogOp(
            E.OVERVIEW_PARAMS.format(config=config_id),
            rr.AnyValues(params_json=json.dumps(_jsonable(params), sort_keys=True)),
            True,
        )
        self._send([op])

    def log_overview_entry(
        self,
        t_new_ns: int,
        outcome: str,
        reason: str,
        gravity_deg: float | None,
        config_id: str = "00000000",
    ) -> None:
        """One window of the sequence overview, on ``sensor_time`` only, under the id of its
        configuration (runs of different options never share an entity)."""
        times = (("sensor_time", "duration", self.sensor_time_s(t_new_ns)),)
        level = "INFO" if outcome == "success" else "WARN"
        c = config_id
        ops = [
            LogOp(
                E.OVERVIEW_OUTCOME.format(config=c),
                rr.TextLog(f"{outcome}: {reason}", level=level),
                False,
                times,
            ),
            LogOp(
                E.OVERVIEW_SUCCESS.format(config=c),
                rr.Scalars(1.0 if outcome == "success" else 0.0),
                False,
                times,
            ),
        ]
        if gravity_deg is not None and np.isfinite(gravity_deg):
            ops.append(
                LogOp(
                    E.OVERVIEW_GRAVITY.format(config=c),
                    rr.Scalars(float(gravity_deg)),
                    False,
                    times,
                )
            )
        self._send(ops)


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
