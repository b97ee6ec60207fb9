"""A catalogue's runs on disk: computing one (resuming its folder) and reading what the folders
hold, finished (``done.json``, written last and atomically), stopped early (the finished units
of ``attempts.csv``) or computed by an older core (``--older``).

Every number comes from the product's evaluation: ``ffinit_core.eval.runner.run_protocol``
(the protocol of ffinit-eval, DESIGN §7) with a ``PipelineSource`` on the run's sequences,
and ``write_tables`` for each run's own summary.md.
"""

from __future__ import annotations

import inspect
import json
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ffinit_core.eval.engine import Deadline
from ffinit_core.eval.source import PipelineSource
from reproduce.fingerprint import git, params_hash, run_fingerprint
from reproduce.runs import Run
from reproduce.sequences import rendered_paths


@dataclass
class RunResult:
    run: Run
    segments: list[Any]
    attempts: list[Any]
    wall_s: float
    tracked: bool
    planned_segments: int | None = None  # set when the run stopped early (partial)
    older_code: str = ""  # the commit that computed it, when the core has changed since

    def select(self, method: str, seqs: Iterable[str] | None = None) -> list[Any]:
        want = None if seqs is None else set(seqs)
        return [s for s in self.segments
                if s.method == method and (want is None or s.seq in want)]  # fmt: skip

    def attempts_of(self, method: str, seqs: Iterable[str] | None = None) -> list[Any]:
        want = None if seqs is None else set(seqs)
        return [a for a in self.attempts
                if a.method == method and (want is None or a.seq in want)]  # fmt: skip


Results = dict[str, RunResult]


def tracking_supported() -> bool:
    """The evaluation can track (issue 12's VIO behind ``run_protocol(track=)``)."""
    from ffinit_core.eval.runner import run_protocol

    return "track" in inspect.signature(run_protocol).parameters


@dataclass(frozen=True)
class Workspace:
    """Where a catalogue's runs live: ``base/<fingerprint>/runs/<name>-<params hash>``, the
    pieces of quick mode in ``base/pieces``. ``groups``: a run's group -> its sequences;
    ``tracking``: the evaluation can track; ``cache``: the prediction cache (None: not stored)."""

    base: Path
    groups: Mapping[str, tuple[str, ...]]
    quick: bool = False
    tracking: bool = True
    cache: Path | None = None

    def tracks(self, run: Run) -> bool:
        return run.track and self.tracking

    def folder(self, run: Run) -> Path:
        return (self.base / run_fingerprint(self.tracks(run)) / "runs"
                / f"{run.name}-{params_hash(run.params())}")  # fmt: skip

    def labels(self, run: Run) -> tuple[str, ...]:
        return self.groups[run.group]

    def source(self, run: Run, paths: Mapping[str, str]) -> PipelineSource:
        """The evaluation's attempt source for a run (its sequences by path, in group order;
        predictions emulated each time when there is no cache)."""
        return PipelineSource(
            model=f"emulator:{run.model}", overrides=dict(run.overrides),
            cache_dir=None if self.cache is None else str(self.cache),
            seqs={q: paths[q] for q in self.labels(run)}, frame_stride=run.attempt_every,
            cache_per_sequence=True,
        )  # fmt: skip


# ---------------------------------------------------------------------------- reading
def load_done(folder: Path, run: Run) -> RunResult | None:
    """A finished run's results, or None when the folder is absent or incomplete."""
    from ffinit_core.eval.report import read_segments
    from ffinit_core.eval.store import read_attempts

    done = folder / "done.json"
    if not done.is_file():
        return None
    try:
        meta = json.loads(done.read_text())
        segs = read_segments(folder / "segments.csv")
        atts = read_attempts(folder / "attempts.csv")
    except (OSError, ValueError) as exc:
        print(f"[reproduce] {folder.name}: unreadable ({exc}); recomputing", flush=True)
        return None
    got = RunResult(run, segs, atts, float(meta["wall_s"]), bool(meta["tracked"]))
    got.older_code = str(meta.get("commit", "?"))
    return got


def load_older(base: Path, folder: Path, run: Run) -> RunResult | None:
    """The newest finished run of the same parameters computed by an older core (another
    fingerprint folder), flagged with its commit; None when there is none."""
    found = sorted(base.glob(f"*/runs/{folder.name}/done.json"), key=lambda q: q.stat().st_mtime)
    for done in reversed(found):
        if done.parent != folder:
            got = load_done(done.parent, run)
            if got is not None:
                return got
    return None


def older_partial(base: Path, folder: Path) -> Path | None:
    """The newest run folder of the same parameters, stopped early, that an older core
    (another fingerprint folder) left (None when there is none)."""
    found = sorted(base.glob(f"*/runs/{folder.name}/attempts.csv"), key=lambda q: q.stat().st_mtime)
    for path in reversed(found):
        if path.parent != folder:
            return path.parent
    return None


def load_partial(folder: Path, run: Run, source: PipelineSource, track: bool) -> RunResult | None:
    """The finished units of a run that stopped early (deadline, interrupt), summarized by
    the evaluation's own functions; None when none finished."""
    from ffinit_core.eval.protocol import summarize_segment
    from ffinit_core.eval.runner import plan_units
    from ffinit_core.eval.store import complete_units, read_attempts

    path = folder / "attempts.csv"
    if not path.is_file():
        return None
    done = complete_units(read_attempts(path))
    units = plan_units(source, list(source.seqs), list(run.methods), run.segment_s)
    kw = {"track": True} if track else {}
    segs, atts = [], []
    for u in units:
        for key in u.keys():
            if key in done:
                atts += done[key]
                segs.append(summarize_segment(done[key], u.segment, t0_ns=u.t0_ns,
                                              window_s=u.window_s, **kw))  # fmt: skip
    if not segs:
        return None
    planned = sum(len(u.methods) for u in units) // max(1, len(run.methods))
    return RunResult(run, segs, atts, float("nan"), track, planned_segments=planned)


def read_finished(ws: Workspace, runs: Iterable[Run]) -> Results:
    """The runs finished by this core."""
    res: Results = {}
    for r in runs:
        got = load_done(ws.folder(r), r)
        if got is not None:
            got.older_code = ""
            res[r.name] = got
    return res


def read_unfinished(ws: Workspace, runs: Iterable[Run], res: Results, todo: list[Run],
                    older: bool) -> None:  # fmt: skip
    """Into ``res``, for the runs neither in it nor to compute now: with ``older`` the ones an
    older core finished (flagged with its commit); then those stopped early (this core's
    folder, else with ``older`` the newest of an older core), their finished units."""
    runs = list(runs)
    if older:
        for r in runs:
            if r.name not in res and r not in todo:
                got = load_older(ws.base, ws.folder(r), r)
                if got is not None:
                    res[r.name] = got
    for r in runs:
        if r.name in res or r in todo:
            continue
        where = ws.folder(r)
        if not (where / "attempts.csv").is_file() and older:
            where = older_partial(ws.base, where)  # the newest one of an older core
        paths = rendered_paths(ws.labels(r), ws.quick, ws.base)
        if where is not None and (where / "attempts.csv").is_file() and paths is not None:
            got = load_partial(where, r, ws.source(r, paths), ws.tracks(r))
            if got is not None:
                own = where == ws.folder(r)
                got.older_code = "" if own else f"core {where.parent.parent.name}"
                res[r.name] = got


# ---------------------------------------------------------------------------- computing
def compute(ws: Workspace, run: Run, paths: Mapping[str, str], engine: Any, progress: bool,
            script: str = "reproduce_paper.py") -> RunResult | None:  # fmt: skip
    """run_protocol over the run's sequences (resumes a partial folder), then its tables
    (``script`` names the run in summary.md); past the engine's deadline the finished units
    only (RunResult.planned_segments set)."""
    from ffinit_core.eval.report import write_tables
    from ffinit_core.eval.runner import run_protocol
    from ffinit_core.io.atomic import write_text_atomic

    folder, track = ws.folder(run), ws.tracks(run)
    source = ws.source(run, paths)
    kw = {"track": True} if track else {}
    t0 = time.perf_counter()
    try:
        pr = run_protocol(folder, list(ws.labels(run)), list(run.methods), source,
                          segment_s=run.segment_s, progress=progress, engine=engine,
                          **kw)  # fmt: skip
    except Deadline:
        got = load_partial(folder, run, source, track)
        if got is not None:
            got.wall_s = time.perf_counter() - t0
        return got
    wall = time.perf_counter() - t0
    note = f"{script} run {run.name}: {json.dumps(run.params())}"
    write_tables(folder, pr.segments, pr.attempts, list(run.methods), notes=[note])
    tracked = any(getattr(s, "success_tracked", None) is not None for s in pr.segments)
    meta = {"run": run.name, "params": run.params(), "wall_s": wall, "tracked": tracked,
            "commit": git("rev-parse", "--short", "HEAD"),
            "computed_units": pr.computed_units, "resumed_units": pr.resumed_units}  # fmt: skip
    write_text_atomic(folder / "done.json", json.dumps(meta, indent=1) + "\n")
    return RunResult(run, pr.segments, pr.attempts, wall, tracked)
