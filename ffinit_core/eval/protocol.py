"""The paper's evaluation protocol (DESIGN.md §7): segments, attempts, T_tot and success.

A sequence is split into segments of ``segment_s`` seconds over its camera frames. In each
segment an attempt is made at every camera frame from segment start + L until one succeeds;
every attempt is recorded. Windows are taken as [t_new - L, t_new], so

    T_tot = (t_new_success - L) - (t_new_first - L) + L = t_new_success - t_new_first + L,

and T_tot = L exactly when the first attempt succeeds. The protocol only needs an
``attempt(t_new_ns) -> InitResult``-like callable, so it is testable with constructed outcomes.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ffinit_core.eval import csv_rows
from ffinit_core.init.window import attempt_times
from ffinit_core.track.evaluate import window_ate
from ffinit_core.types import NS_PER_S, finite_or_none

#: Errors of an attempt, as InitResult.errors names them.
ERROR_KEYS = (
    "gravity_deg_linear",
    "gravity_deg_refined",
    "velocity_mps_linear",
    "velocity_mps_refined",
    "scale_pct_linear",
    "scale_pct_refined",
)
#: Failure categories counted per segment (records.CATEGORIES).
FAIL_CATEGORIES = ("obs", "lin", "nl", "cov", "error")
#: Tracking columns (issue 12) of a successful attempt: Win. ATE, Traj. ATE (m, deg), the
#: track's outcome ("" not tracked, "ok", or track.diverged / track.lost / track.ate /
#: track.error) and its message and time. Files written before them read back with blanks.
TRACK_COLUMNS = ("win_ate_m", "traj_ate_m", "traj_ate_deg", "track", "track_message", "track_ms")
#: The track outcome of a window the paper counts as initialized (criterion iii).
TRACK_OK = "ok"

Attempt = Callable[[int], Any]


@dataclass(frozen=True)
class Segment:
    """One protocol segment: [t_start_ns, t_end_ns) and the camera frames attempted in it."""

    index: int
    t_start_ns: int
    t_end_ns: int
    attempt_t_ns: tuple[int, ...]


def split_segments(
    frame_t_ns: np.ndarray, segment_s: float = 10.0, window_s: float = 0.5
) -> list[Segment]:
    """Segments of ``segment_s`` from the first camera frame.

    Full segments always; the trailing remainder only when it is at least half a segment long
    (or when the sequence is shorter than one segment), as the paper's 10 s split of a 141 s
    sequence gives 14 segments. Each segment attempts every frame with
    t_new >= start + L and t_new < end.
    """
    t = np.asarray(frame_t_ns, dtype=np.int64)
    if t.size == 0:
        return []
    seg_ns = int(round(segment_s * NS_PER_S))
    t0, t_last = int(t[0]), int(t[-1])
    span = t_last - t0
    n_full = span // seg_ns
    remainder = span - n_full * seg_ns
    n = int(n_full + (1 if (remainder >= seg_ns / 2 or n_full == 0) else 0))
    out = []
    for k in range(n):
        start = t0 + k * seg_ns
        end = start + seg_ns if k < n - 1 or k < n_full else t_last + 1
        sel = attempt_times(t, window_s, start, end)
        out.append(Segment(k, start, end, tuple(int(x) for x in sel)))
    return out


@dataclass
class AttemptRecord:
    """One attempt, as one row of attempts.csv (timing_ms kept as a JSON object)."""

    seq: str
    method: str
    sweep: str
    segment: int
    attempt: int
    attempts_in_segment: int
    t_new_ns: int
    t_new_s: float
    t_start_ns: int
    success: bool
    category: str
    reason: str
    message: str
    gravity_deg_linear: float | None = None
    gravity_deg_refined: float | None = None
    velocity_mps_linear: float | None = None
    velocity_mps_refined: float | None = None
    scale_pct_linear: float | None = None
    scale_pct_refined: float | None = None
    time_ms: float | None = field(default=None, metadata=csv_rows.MS)
    timing_ms: dict = field(default_factory=dict, metadata=csv_rows.MS)
    win_ate_m: float | None = None
    traj_ate_m: float | None = None
    traj_ate_deg: float | None = None
    track: str = ""
    track_message: str = ""
    track_ms: float | None = field(default=None, metadata=csv_rows.MS)

    @classmethod
    def columns(cls) -> list[str]:
        return csv_rows.columns(cls)

    @classmethod
    def legacy_columns(cls) -> list[str]:
        """The header of attempts.csv before the tracking columns (still read, for resume)."""
        return [c for c in cls.columns() if c not in TRACK_COLUMNS]

    def to_row(self) -> dict[str, str]:
        """CSV cells (csv_rows): exact float repr, empty for None, timings to 1 µs."""
        return csv_rows.to_row(self)

    @classmethod
    def from_row(cls, row: dict[str, str]) -> AttemptRecord:
        return csv_rows.from_row(cls, row)


def _num(value: Any) -> float | None:
    """A finite float rounded to 10 significant digits, or None (errors may be None, NaN or
    numpy scalars). Rounding makes a row read back from attempts.csv equal to the row in
    memory, and hides last-digit jitter of the model's true scale between processes."""
    v = finite_or_none(value)
    return None if v is None else float(f"{v:.10g}")


def record_from_result(
    result: Any,
    *,
    seq: str,
    method: str,
    sweep: str,
    segment: int,
    attempt: int,
    t_new_ns: int,
    t0_ns: int,
    window_ns: int,
    wall_ms: float,
) -> AttemptRecord:
    """Flatten an InitResult-like outcome (success, failure, errors, timing_ms) to a row."""
    failure = getattr(result, "failure", None)
    success = bool(getattr(result, "success", False)) and failure is None
    errors = getattr(result, "errors", None) or {}
    timing = {
        k: round(float(v), 3) for k, v in (getattr(result, "timing_ms", None) or {}).items()
    }  # 1 µs, as written in attempts.csv
    total = timing.get("total", round(wall_ms, 3))
    stages = {k: v for k, v in timing.items() if k != "total"}
    win = window_ate(result) if success else None
    return AttemptRecord(
        seq=seq,
        method=method,
        sweep=sweep,
        segment=segment,
        attempt=attempt,
        attempts_in_segment=-1,  # filled in when the segment is closed
        t_new_ns=int(t_new_ns),
        t_new_s=(int(t_new_ns) - t0_ns) / NS_PER_S,
        t_start_ns=int(t_new_ns) - window_ns,
        success=success,
        category="" if success else str(getattr(failure, "category", "error")),
        reason="" if success else str(getattr(failure, "reason", "error.unknown")),
        message="" if success else _one_line(getattr(failure, "message", "")),
        **{k: _num(errors.get(k)) for k in ERROR_KEYS},
        time_ms=float(total),
        timing_ms=stages,
        win_ate_m=None if win is None else _num(win[0]),
    )


def add_track(rec: AttemptRecord, outcome: Any, ms: float) -> None:
    """Fill a successful attempt's tracking columns from a TrackOutcome-like outcome
    (traj_ate_m, traj_ate_deg, failure), or from the exception that stopped the tracking."""
    if isinstance(outcome, BaseException):
        rec.track = "track.error"
        rec.track_message = _one_line(f"{type(outcome).__name__}: {outcome}")
    else:
        failure = getattr(outcome, "failure", None)
        rec.track = TRACK_OK if failure is None else str(failure.reason)
        rec.track_message = "" if failure is None else _one_line(failure.message)
        rec.traj_ate_m = _num(getattr(outcome, "traj_ate_m", None))
        rec.traj_ate_deg = _num(getattr(outcome, "traj_ate_deg", None))
    rec.track_ms = round(float(ms), 3)


def _one_line(text: Any) -> str:
    return " ".join(str(text).split())


@dataclass
class _ErrorFailure:
    category: str
    reason: str
    message: str


@dataclass
class _ErrorResult:
    """Stands in for an InitResult when the attempt raised: failure ``error.<type>``."""

    failure: _ErrorFailure
    success: bool = False
    errors: dict = field(default_factory=dict)
    timing_ms: dict = field(default_factory=dict)


def run_segment(
    attempt: Attempt,
    segment: Segment,
    *,
    seq: str,
    method: str,
    window_s: float,
    t0_ns: int,
    sweep: str = "",
    on_success: Callable[[Any, AttemptRecord], None] | None = None,
    clock: Callable[[], float] | None = None,
) -> list[AttemptRecord]:
    """Attempt at every frame of the segment until one succeeds; return every attempt.

    An exception in an attempt becomes a failure with category ``error`` and reason
    ``error.<ExceptionType>``; KeyboardInterrupt and SystemExit still stop the run.
    ``on_success(result, record)`` sees the successful InitResult (e.g. to write its poses).
    """
    hook = None if on_success is None else (lambda _m, res, rec: on_success(res, rec))
    return run_segment_methods(
        {method: attempt}, segment, seq=seq, window_s=window_s, t0_ns=t0_ns, sweep=sweep,
        on_success=hook, clock=clock,
    )[method]  # fmt: skip


def run_segment_methods(
    attempts: dict[str, Attempt],
    segment: Segment,
    *,
    seq: str,
    window_s: float,
    t0_ns: int,
    sweep: str = "",
    on_success: Callable[[str, Any, AttemptRecord], None] | None = None,
    clock: Callable[[], float] | None = None,
) -> dict[str, list[AttemptRecord]]:
    """The protocol for several methods on one segment, frame by frame.

    At each frame every method that has not succeeded yet attempts, in the given order, so
    consecutive attempts share the same window (the model's prediction can be reused). The
    rows of each method are exactly those of running it alone.
    """
    import time

    clock = clock or time.perf_counter
    window_ns = int(round(window_s * NS_PER_S))
    records: dict[str, list[AttemptRecord]] = {m: [] for m in attempts}
    pending = list(attempts)
    for i, t_new in enumerate(segment.attempt_t_ns):
        if not pending:
            break
        for method in list(pending):
            start = clock()
            try:
                result = attempts[method](t_new)
            except Exception as exc:  # noqa: BLE001 - the protocol records every failure
                result = _ErrorResult(
                    _ErrorFailure("error", f"error.{type(exc).__name__}", _one_line(exc))
                )
            wall_ms = (clock() - start) * 1e3
            rec = record_from_result(
                result,
                seq=seq,
                method=method,
                sweep=sweep,
                segment=segment.index,
                attempt=i,
                t_new_ns=t_new,
                t0_ns=t0_ns,
                window_ns=window_ns,
                wall_ms=wall_ms,
            )
            records[method].append(rec)
            if rec.success:
                pending.remove(method)
                if on_success is not None:
                    on_success(method, result, rec)
    for recs in records.values():
        for rec in recs:
            rec.attempts_in_segment = len(recs)
    return records


@dataclass
class SegmentOutcome:
    """One row of segments.csv: success, T_tot, the successful errors, failures before it."""

    seq: str
    method: str
    sweep: str
    segment: int
    t_start_s: float
    t_end_s: float
    frames: int
    attempts: int
    success: bool
    t_new_s: float | None
    T_tot_s: float | None
    gravity_deg_linear: float | None = None
    gravity_deg_refined: float | None = None
    velocity_mps_linear: float | None = None
    velocity_mps_refined: float | None = None
    scale_pct_linear: float | None = None
    scale_pct_refined: float | None = None
    fail_obs: int = 0
    fail_lin: int = 0
    fail_nl: int = 0
    fail_cov: int = 0
    fail_error: int = 0
    fail_reasons: str = ""
    mean_attempt_ms: float | None = field(default=None, metadata=csv_rows.MS)
    win_ate_m: float | None = None
    traj_ate_m: float | None = None
    traj_ate_deg: float | None = None
    track: str = ""
    success_tracked: bool | None = None  # the paper's success; None: tracking was off

    @classmethod
    def columns(cls) -> list[str]:
        return csv_rows.columns(cls)

    def to_row(self) -> dict[str, str]:
        return csv_rows.to_row(self)

    @classmethod
    def from_row(cls, row: dict[str, str]) -> SegmentOutcome:
        """A row back (files before the tracking columns: blanks)."""
        return csv_rows.from_row(cls, row)


def summarize_segment(
    records: Iterable[AttemptRecord],
    segment: Segment,
    *,
    t0_ns: int,
    window_s: float,
    track: bool = False,
) -> SegmentOutcome:
    """Close a segment: T_tot = t_new(success) - t_new(first attempt) + L; failure counts.

    track: the run tracked its successes, so success_tracked (the paper's success: the
    initialization succeeded and its track stayed under the ATE bound) is True or False."""
    recs = sorted(records, key=lambda r: r.attempt)
    if not recs:
        raise ValueError(f"segment {segment.index} has no attempts")
    head = recs[0]
    ok = [r for r in recs if r.success]
    success = ok[0] if ok else None
    failed = [r for r in recs if not r.success]
    counts = Counter(r.category for r in failed)
    reasons = Counter(r.reason for r in failed)
    times = [r.time_ms for r in recs if r.time_ms is not None]
    T_tot = None
    if success is not None:
        T_tot = (success.t_new_ns - head.t_new_ns) / NS_PER_S + window_s
    return SegmentOutcome(
        seq=head.seq,
        method=head.method,
        sweep=head.sweep,
        segment=segment.index,
        t_start_s=(segment.t_start_ns - t0_ns) / NS_PER_S,
        t_end_s=(segment.t_end_ns - t0_ns) / NS_PER_S,
        frames=len(segment.attempt_t_ns),
        attempts=len(recs),
        success=success is not None,
        t_new_s=None if success is None else success.t_new_s,
        T_tot_s=T_tot,
        **{k: (getattr(success, k) if success is not None else None) for k in ERROR_KEYS},
        fail_obs=counts.get("obs", 0),
        fail_lin=counts.get("lin", 0),
        fail_nl=counts.get("nl", 0),
        fail_cov=counts.get("cov", 0),
        fail_error=counts.get("error", 0),
        fail_reasons=";".join(f"{k}:{v}" for k, v in sorted(reasons.items())),
        mean_attempt_ms=float(np.mean(times)) if times else None,
        win_ate_m=None if success is None else success.win_ate_m,
        traj_ate_m=None if success is None else success.traj_ate_m,
        traj_ate_deg=None if success is None else success.traj_ate_deg,
        track="" if success is None else success.track,
        success_tracked=(success is not None and success.track == TRACK_OK) if track else None,
    )
