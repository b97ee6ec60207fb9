"""The attempt stream under the Rerun sink: every log call is a ``LogOp`` sent to the live
stream at once and committed to the ``RecordingBook`` (app/recording.py) with its attempt as
one unit (``begin_attempt`` / ``end_attempt``), on two timelines: ``attempt`` (sequence, one
per attempt of the session) and ``sensor_time`` (duration since the sequence's first camera
frame, of the attempt's newest frame).

Nothing of an earlier attempt stays visible, and no ``Clear`` is used (a Clear over a
Pinhole's entity breaks Rerun's transform tree: "does not form the root of a 2D subspace"):
every entity the previous attempt logged and this one did not is logged empty
(``Archetype.cleared()``). Requests and the sequence overview are logged outside the
attempts. app/rerun_sink.py is what is logged for each stage.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import rerun as rr

from app.recording import LogOp, RecordingBook, StreamTarget
from app.scene import GREEN, RED, AttemptScene
from app.viewer_marker import marker_image
from layouts import entities as E

CLASS_INLIER, CLASS_OUTLIER = 0, 1


class AttemptStream:
    """The live stream and the book of one session's attempts (see the module doc).

    sequence gives the calibration (R_I_C, p_I_C) and t0; grid the model-grid camera
    (``.K``, ``.width``, ``.height``) for the frusta; both optional (tests, unknown data).
    points_stride: every n-th point-map pixel goes to ``world/points/all``.
    marker: log the attempt number as an image (app/viewer_marker.py) after every attempt.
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
        marker: bool = False,
    ):
        self.target = StreamTarget(rec) if rec is not None else None
        self.sequence = sequence
        self.grid = grid
        self.book = book
        self.points_stride = points_stride
        self.jpeg_quality = jpeg_quality
        self.marker = marker
        self._ops: list[LogOp] = []
        self._times: tuple = ()
        self._records: dict[str, Any] = {}  # this attempt's, until its scene is built
        self._scene: tuple[int, AttemptScene] | None = None  # set by the sink's result
        self._head = ""  # "attempt k · window w · t = x s"
        self._logged: dict[str, set[type]] = {}  # entities the previous attempt logged
        self._now: dict[str, set[type]] = {}  # ... and this one
        self._pinholes: set[str] = set()  # keyframe entities with their static Pinhole
        self._keyframes: dict[str, int] = {"estimate": 0, "truth": 0}  # entities created
        self.attempt = -1
        self.request_count = 0
        self._log_static()

    # ----------------------------------------------------------------- plumbing
    def _emit(
        self, path: str, archetype: Any, static: bool = False, commit: bool = False,
        track: bool = True,
    ) -> None:  # fmt: skip
        """Log one op: live now, into the book with the attempt (or at once: ``commit``);
        ``track``: remember that this attempt logged the entity (end_attempt empties the
        entities an attempt no longer logs)."""
        op = LogOp(path, archetype, static, () if static else self._times)
        if self.target is not None:
            self.target.apply(op)
        if commit:
            if self.book is not None:
                self.book.commit([op])
            return
        self._ops.append(op)
        if track:
            self._now.setdefault(path, set()).add(type(archetype))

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
        self._ops = []
        self._records = {}
        self._scene = None
        self._now = {}
        self._times = (
            ("attempt", "sequence", self.attempt),
            ("sensor_time", "duration", self.sensor_time_s(t_new_ns)),
        )
        window = params.get("window_index")
        where = f" · window {window}" if window is not None else ""
        self._head = f"attempt {self.attempt}{where} · t = {self.sensor_time_s(t_new_ns):.2f} s"
        if params.get("why"):  # a substituted attempt of a "why?" (app.explain_view.WhyRecorder)
            self._head += f" · why: {params['why']}"
        text = json.dumps(_jsonable(params), sort_keys=True)
        self._emit(
            E.PARAMS,
            rr.AnyValues(attempt_index=self.attempt, t_new_ns=int(t_new_ns), params_json=text),
        )
        lines = [f"# {self._head}", "", "| parameter | value |", "|---|---|"]
        lines += [f"| {k} | {v} |" for k, v in sorted(_jsonable(params).items())]
        self._emit(E.PARAMS_TEXT, rr.TextDocument("\n".join(lines), media_type="text/markdown"))

    def end_attempt(self) -> None:
        """Empty what the previous attempt logged and this one did not, log the marker, and
        commit the attempt's ops to the book as one unit."""
        for path in sorted(set(self._logged) - set(self._now)):
            for kind in self._logged[path]:
                if hasattr(kind, "cleared"):
                    self._emit(path, kind.cleared(), track=False)
        if self.marker:
            self._emit(E.MARKER, rr.Image(marker_image(self.attempt)), track=False)
        if self.book is not None:
            self.book.commit(self._ops)
        self._logged, self._now = self._now, {}
        self._ops = []
        self._records = {}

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
        if self.target is not None:
            self.target.apply(op)
        if self.book is not None:
            self.book.commit([op])

    def log_overview_config(self, config_id: str, params: dict[str, Any]) -> None:
        """The options of one overview run (static, under its configuration id)."""
        op = LogOp(
            E.OVERVIEW_PARAMS.format(config=config_id),
            rr.AnyValues(params_json=json.dumps(_jsonable(params), sort_keys=True)),
            True,
        )
        if self.target is not None:
            self.target.apply(op)
        if self.book is not None:
            self.book.commit([op])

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
        for op in ops:
            if self.target is not None:
                self.target.apply(op)
        if self.book is not None:
            self.book.commit(ops)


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
