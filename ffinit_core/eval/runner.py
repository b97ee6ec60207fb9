"""Run the protocol over (sequence, method, segment) units: resumable, optionally in parallel.

Units are independent (each attempt is a stateless function of its window), so an engine
(``engine.py``: this process, a process pool, a Ray cluster) gives the same rows as one
process; the log is rewritten in canonical order at the end so attempts.csv does not depend
on the engine or ``jobs``. Workers return rows and pose files; this process is the only writer.
Nothing here imports a UI: observers (e.g. the Rerun sink) are passed in by the application.
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Callable, Sequence
from contextlib import closing
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ffinit_core.errors import ConfigError
from ffinit_core.eval.engine import Engine, LocalEngine
from ffinit_core.eval.protocol import (
    Attempt,
    AttemptRecord,
    Segment,
    SegmentOutcome,
    add_nees,
    add_track,
    run_segment_methods,
    split_segments,
    summarize_segment,
)
from ffinit_core.eval.store import AttemptLog, UnitKey
from ffinit_core.io.atomic import remove_stale_temporaries, write_text_atomic


class AttemptSource(Protocol):
    """Where attempts come from: the real pipeline (source.PipelineSource) or a test stub.

    Must be picklable for ``jobs > 1``.
    """

    def window_s(self, seq: str) -> float: ...

    def frame_times(self, seq: str) -> np.ndarray: ...

    def attempt_fn(self, seq: str, method: str, observers: Sequence[Any] = ()) -> Attempt: ...

    def params(self) -> dict: ...

    # optional (tracking, issue 12): track_fn(seq, method) -> f(InitResult, t_end_ns) giving
    # a TrackOutcome-like object (traj_ate_m, traj_ate_deg, failure; track.evaluate). A
    # source without it is not tracked.


class Recorder(Protocol):
    """In-process hook around every attempt (the app's .rrd recorder): the observers handed
    to the pipeline, and a wrapper that sees each attempt begin and end."""

    def observers(self, seq: str, method: str) -> Sequence[Any]: ...

    def wrap(self, seq: str, method: str, attempt: Attempt) -> Attempt: ...


@dataclass(frozen=True)
class Unit:
    """One segment of one sequence for the methods still to run on it: the unit of work, of
    the pool and of resuming. Methods attempt frame by frame together (shared windows)."""

    seq: str
    methods: tuple[str, ...]
    sweep: str
    segment: Segment
    t0_ns: int
    window_s: float

    def keys(self) -> list[UnitKey]:
        """The (seq, method, sweep, segment) rows groups this unit produces."""
        return [(self.seq, m, self.sweep, self.segment.index) for m in self.methods]


@dataclass
class ProtocolRun:
    """Everything a run produced, in canonical order."""

    attempts: list[AttemptRecord]
    segments: list[SegmentOutcome]
    computed_units: int
    resumed_units: int


def plan_units(
    source: AttemptSource, seqs: list[str], methods: list[str], segment_s: float, sweep: str = ""
) -> list[Unit]:
    """One unit per (sequence, segment) with at least one attempt frame, all methods."""
    units = []
    for seq in seqs:
        t = np.asarray(source.frame_times(seq), dtype=np.int64)
        L = source.window_s(seq)
        for seg in split_segments(t, segment_s, L):
            if seg.attempt_t_ns:
                units.append(Unit(seq, tuple(methods), sweep, seg, int(t[0]), L))
    return units


def canonical_order(units: list[Unit]) -> list[UnitKey]:
    """Rows are ordered by sequence, method, segment whatever ran first or where."""
    keys = [k for u in units for k in u.keys()]
    seq_rank = {s: i for i, s in enumerate(dict.fromkeys(k[0] for k in keys))}
    meth_rank = {m: i for i, m in enumerate(dict.fromkeys(k[1] for k in keys))}
    return sorted(keys, key=lambda k: (seq_rank[k[0]], meth_rank[k[1]], k[3]))


def track_success(
    source: AttemptSource, unit: Unit, method: str, result: Any, rec: AttemptRecord,
    traj_dir: Path | None, clock: Callable[[], float] | None = None,
) -> None:  # fmt: skip
    """Track a successful attempt to the end of its segment (once per segment and method) and
    fill its row's tracking columns; the tracked and true trajectories go to traj_dir. An
    exception in the tracker is the row's ``track.error``, never the run's end."""
    import time

    clock = clock or time.perf_counter
    tic = clock()
    try:
        outcome = source.track_fn(unit.seq, method)(result, unit.segment.t_end_ns - 1)
    except Exception as exc:  # noqa: BLE001 - recorded in the row, like an attempt's error
        outcome = exc
    add_track(rec, outcome, 1e3 * (clock() - tic))
    if traj_dir is not None and not isinstance(outcome, BaseException):
        from ffinit_core.eval.trajectories import write_track_poses

        write_track_poses(outcome, traj_dir / unit.seq / method, unit.segment.index)


def run_unit(
    source: AttemptSource,
    unit: Unit,
    traj_dir: Path | None,
    recorder: Recorder | None = None,
    clock: Callable[[], float] | None = None,
    track: bool = False,
) -> list[AttemptRecord]:
    """All attempts of one unit; the successful attempts' keyframe poses go to traj_dir;
    track: each success is tracked to the segment's end (``track_success``)."""
    attempts = {}
    for m in unit.methods:
        if recorder is None:
            attempts[m] = source.attempt_fn(unit.seq, m)
        else:
            fn = source.attempt_fn(unit.seq, m, recorder.observers(unit.seq, m))
            attempts[m] = recorder.wrap(unit.seq, m, fn)

    def on_success(method: str, result: Any, rec: AttemptRecord) -> None:
        if hasattr(source, "sequence"):  # NEES of the newest state against the truth
            from ffinit_core.eval.consistency import nees, newest_truth

            truth = newest_truth(source.sequence(unit.seq), rec.t_new_ns)
            add_nees(rec, nees(result, truth))
        if traj_dir is not None:
            from ffinit_core.eval.trajectories import write_attempt_poses

            write_attempt_poses(result, traj_dir / unit.seq / method, unit.segment.index)
        if track and hasattr(source, "track_fn"):
            track_success(source, unit, method, result, rec, traj_dir, clock)

    by_method = run_segment_methods(
        attempts,
        unit.segment,
        seq=unit.seq,
        window_s=unit.window_s,
        t0_ns=unit.t0_ns,
        sweep=unit.sweep,
        on_success=on_success,
        clock=clock,
    )
    return [r for m in unit.methods for r in by_method[m]]


def run_unit_relayed(
    source: AttemptSource,
    unit: Unit,
    recorder: Recorder | None = None,
    clock: Callable[[], float] | None = None,
    poses: bool = True,
    track: bool = False,
) -> tuple[list[AttemptRecord], dict[str, str]]:
    """run_unit with the pose files written to a scratch folder and handed back as
    {path relative to trajectories/: text}: the driver writes them (a worker on another node
    need not see the output folder)."""
    with tempfile.TemporaryDirectory(prefix="ffinit-unit-") as tmp:
        recs = run_unit(source, unit, Path(tmp) if poses else None, recorder, clock, track)
        files = {
            p.relative_to(tmp).as_posix(): p.read_text()
            for p in sorted(Path(tmp).rglob("*"))
            if p.is_file()
        }
    return recs, files


def _check_params(out_dir: Path, params: dict) -> None:
    """Refuse to resume into a folder produced with other parameters (rows would mix)."""
    path = out_dir / "run.json"
    text = json.dumps(params, sort_keys=True, indent=1, default=str)
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except (OSError, ValueError):
            old = None
        if old is not None and old != json.loads(text):
            raise ConfigError(
                "out",
                str(out_dir),
                f"a fresh folder: {path} was written with other parameters ({old})",
            )
    write_text_atomic(path, text + "\n")


def run_protocol(
    out_dir: Path | str,
    seqs: list[str],
    methods: list[str],
    source: AttemptSource,
    *,
    segment_s: float = 10.0,
    jobs: int = 1,
    sweep: str = "",
    progress: bool = True,
    recorder: Recorder | None = None,
    write_poses: bool = True,
    on_unit: Callable[[Unit, list[AttemptRecord]], None] | None = None,
    clock: Callable[[], float] | None = None,
    engine: Engine | None = None,
    track: bool = False,
) -> ProtocolRun:
    """Run (or resume) the protocol into out_dir/attempts.csv; return attempts and segments.

    Finished units found in attempts.csv are not recomputed. ``engine`` runs the units
    (default ``LocalEngine(jobs)``). A recorder only works in-process, so it forces
    ``LocalEngine(1)``. ``clock`` (picklable; default time.perf_counter) times attempts whose
    result carries no ``timing_ms["total"]``. ``track``: track every segment's successful
    attempt to the segment's end inside the unit (the paper's success, DESIGN §7; the source
    must have ``track_fn``); run.json records it, so a tracked run never resumes untracked.
    """
    from tqdm import tqdm

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if segment_s <= 0:
        raise ConfigError("segment", segment_s, "a positive segment length in seconds")
    if jobs < 1:
        raise ConfigError("jobs", jobs, "at least 1 worker process")
    track = bool(track) and hasattr(source, "track_fn")
    params = {"segment_s": segment_s, "sweep": sweep, **source.params()}
    # A run killed inside an atomic write (kill -9, a lost node) leaves a temporary file
    # beside its target, never a half target: the resume removes them (one writer per folder;
    # a prediction cache inside it may have other writers: its .npz.tmp files stay).
    remove_stale_temporaries(out_dir, keep_suffixes=(".npz.tmp",))
    _check_params(out_dir, params | ({"track": True} if track else {}))
    units = plan_units(source, seqs, methods, segment_s, sweep)
    order = canonical_order(units)
    log = AttemptLog(out_dir / "attempts.csv")
    todo = []
    for u in units:  # only the methods of a segment not yet in attempts.csv
        missing = tuple(m for m, k in zip(u.methods, u.keys(), strict=True) if k not in log.done)
        if missing:
            todo.append(Unit(u.seq, missing, u.sweep, u.segment, u.t0_ns, u.window_s))
    resumed = len(units) - len(todo)
    traj_dir = out_dir / "trajectories"
    if recorder is not None or engine is None:
        engine = LocalEngine(1 if recorder is not None else jobs)
    label = f"ffinit-eval {sweep}".strip()
    bar = tqdm(total=len(units), initial=resumed, desc=f"{label} [{engine.describe()}]",
               unit="seg", disable=not progress)  # fmt: skip

    def finish(unit: Unit, result: tuple[list[AttemptRecord], dict[str, str]]) -> None:
        recs, files = result
        for rel, text in files.items():  # the poses before the rows that count the unit done
            write_text_atomic(traj_dir / rel, text)
        log.append(recs)
        if on_unit is not None:
            on_unit(unit, recs)
        ok = sum(r.success for r in recs)
        bar.set_description_str(f"{label} [{engine.describe()}]", refresh=False)
        bar.set_postfix_str(f"{unit.seq} seg {unit.segment.index}: {ok}/{len(unit.methods)} ok")
        bar.update(1)

    work = partial(run_unit_relayed, source, recorder=recorder, clock=clock, poses=write_poses,
                   track=track)  # fmt: skip
    try:
        name = lambda u: f"{u.seq} segment {u.segment.index}"  # noqa: E731
        with closing(engine.map(work, todo, name=name)) as results:
            for unit, result in results:
                finish(unit, result)
    finally:
        bar.close()
    planned = set(order)
    attempts = [r for r in log.finalize(order) if (r.seq, r.method, r.sweep, r.segment) in planned]
    by_key: dict[UnitKey, list[AttemptRecord]] = {}
    for rec in attempts:
        by_key.setdefault((rec.seq, rec.method, rec.sweep, rec.segment), []).append(rec)
    seg_of = {k: u for u in units for k in u.keys()}
    segments = [
        summarize_segment(by_key[k], seg_of[k].segment, t0_ns=seg_of[k].t0_ns,
                          window_s=seg_of[k].window_s, track=track)
        for k in order
        if k in by_key
    ]  # fmt: skip
    return ProtocolRun(attempts, segments, len(todo), resumed)
