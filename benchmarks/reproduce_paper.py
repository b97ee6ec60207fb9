"""The paper's tables side by side with ours: writes docs/reproduction.md (issue 14 part 5).

    nice -n 5 python benchmarks/reproduce_paper.py --jobs 2           # full twins, ~1 h
    python benchmarks/reproduce_paper.py --quick --jobs 2             # 11 s / 8 s pieces
    python benchmarks/reproduce_paper.py --only 'tumvi_vggt*'         # some runs only

Every number of ours comes from the product's evaluation: ``ffinit_core.eval.runner.
run_protocol`` (the protocol of ffinit-eval, DESIGN §7) over the twins of the paper's
sequences (sample_data/twin_*, the degraded set office_01 .. outdoor_04), with the
registered methods, the emulated model (behind the prediction cache unless --no-cache), and
``write_tables`` for each run's own summary.md. A *run* is one configuration (model,
options, methods) over one group of sequences, in its own folder under the work dir; the
runner resumes it unit by unit, and a finished run (``done.json``, written last and
atomically) is skipped. The folder names carry a hash of the run's parameters and of the
core's source (NOT_NUMBERS aside), so a code change recomputes instead of mixing results.
One process pool serves every run (sessions are opened once per worker).

Tracking (issue 12): when the evaluation reports the paper's success (``success_tracked``,
Win. / Traj. ATE), SR is the paper's; before that the SR cells are today's self-declared
SR_init and are labelled so. ``--quick`` renders short pieces of every sequence into the work
dir (one 10 s segment each) and writes its own reproduction.md there: a smoke run, not
numbers to quote.
"""

from __future__ import annotations

import argparse
import fnmatch
import functools
import hashlib
import inspect
import json
import os
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, ThreadPoolExecutor, wait
from dataclasses import dataclass, replace
from datetime import datetime, timezone
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from paper_tables import CALIBRATED, PAPER, PaperTable, parse_cell, verify_transcription  # noqa: E402

from ffinit_core.eval.source import PipelineSource  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_data"
DOC = ROOT / "docs" / "reproduction.md"
NOTES_BEGIN = "<!-- notes: hand-written, kept by reproduce_paper.py -->"
NOTES_END = "<!-- end of notes -->"

GROUPS: dict[str, tuple[str, ...]] = {
    "tumvi": ("twin_room1", "twin_room2", "twin_room3"),
    "euroc": ("twin_V1_01", "twin_V1_02", "twin_V1_03"),
    "degraded": ("office_01", "office_02", "printer_01", "printer_02", "lift_01", "lift_02",
                 "outdoor_01", "outdoor_02", "outdoor_03", "outdoor_04"),
}  # fmt: skip
#: The paper's column of each twin.
PAPER_SEQ = {f"twin_room{i}": f"room{i}" for i in (1, 2, 3)} | {
    f"twin_V1_0{i}": f"V1_0{i}" for i in (1, 2, 3)
}
#: Paper column / row label -> registered method.
METHOD_OF = {
    "Dong-Si": "dongsi", "Dep.(AB)": "dep_ab", "Dep.(Const.)": "dep_const",
    "Ours (SC)": "sc", "Ours (FF)": "ff", "LC": "lc",
}  # fmt: skip
#: Quick mode: a piece of every sequence (twins from start_s + offset; degraded from 0).
QUICK_TWIN = (20.0, 11.0)  # offset, duration (s): one 10 s segment
QUICK_DEGRADED_S = 8.0


@dataclass(frozen=True)
class Run:
    """One configuration over one group: the unit of resuming and of the work dir."""

    name: str
    group: str
    methods: tuple[str, ...]
    model: str = "vggt"
    overrides: tuple[tuple[str, Any], ...] = ()
    segment_s: float = 10.0
    attempt_every: int = 1  # attempt at every n-th camera frame (StridedSource)
    track: bool = False  # the paper's SR needs the VIO tracking (issue 12), when available

    def params(self) -> dict:
        return {"group": self.group, "methods": list(self.methods), "model": self.model,
                "overrides": dict(self.overrides), "segment_s": self.segment_s,
                "attempt_every": self.attempt_every, "track": self.track}  # fmt: skip


ALL5 = ("ff", "sc", "dongsi", "dep_ab", "dep_const")
SELF5 = ("ff", "dep_const", "dep_ab", "dongsi", "lc")
# The paper's self-collected protocol is one initialization per ~25 s sequence with a 2 s
# window: one segment over the whole sequence (the remainder rule gives one when it is longer
# than the sequence).
RUNS: tuple[Run, ...] = (
    Run("tumvi_vggt", "tumvi", ALL5, track=True),
    Run("euroc_vggt", "euroc", ALL5, track=True),
    Run("degraded_2s", "degraded", SELF5, overrides=(("window", 2.0),), segment_s=30.0,
        attempt_every=3, track=True),
    Run("tumvi_vggt_noransac", "tumvi", ("ff",), overrides=(("ransac", False),)),
    Run("euroc_vggt_noransac", "euroc", ("ff",), overrides=(("ransac", False),)),
    Run("tumvi_vggt_grid1", "tumvi", ("ff",), overrides=(("grid", 1),)),
    Run("tumvi_vggt_w1.0", "tumvi", ("ff", "sc", "lc"), overrides=(("window", 1.0),)),
    Run("tumvi_vggt_w1.5", "tumvi", ("ff", "sc"), overrides=(("window", 1.5),)),
    Run("tumvi_vggt_w2.0", "tumvi", ("ff", "sc"), overrides=(("window", 2.0),)),
    *(Run(f"tumvi_vggt_K{k}", "tumvi", ("ff",), overrides=(("K", k),))
      for k in (10, 20, 50, 200, 500, 1000)),
    Run("tumvi_pi3", "tumvi", ("ff",), model="pi3"),
    Run("tumvi_pi3_noransac", "tumvi", ("ff",), model="pi3", overrides=(("ransac", False),)),
    Run("tumvi_pi3_grid1", "tumvi", ("ff",), model="pi3", overrides=(("grid", 1),)),
    *(Run(f"tumvi_pi3_K{k}", "tumvi", ("ff",), model="pi3", overrides=(("K", k),))
      for k in (20, 50, 200, 500, 1000)),
)  # fmt: skip
RUN_BY_NAME = {r.name: r for r in RUNS}


# ---------------------------------------------------------------------------- statistics
class InitOnly(float):
    """An SR that is SR_init (the run did not track): printed with a ° mark."""


@dataclass
class Stats:
    """Pooled over the segments of some sequences (means over the initialized ones)."""

    segments: int
    initialized: int
    tracked: int | None  # the paper's success; None when the run did not track
    T_tot: float | None
    grav_lin: float | None
    vel_lin: float | None
    scale_lin: float | None
    scale_nl: float | None
    win_ate: tuple[float | None, float | None]  # (deg, m)
    traj_ate: tuple[float | None, float | None]

    @property
    def sr_init(self) -> float | None:
        return 100.0 * self.initialized / self.segments if self.segments else None

    @property
    def sr(self) -> float | None:
        """The paper's SR when tracked, else SR_init."""
        if self.tracked is None:
            return None if self.sr_init is None else InitOnly(self.sr_init)
        return 100.0 * self.tracked / self.segments if self.segments else None


#: Track outcomes whose VIO ran to the end of the segment (ok, or over the ATE bound).
TRACK_RAN = ("ok", "track.ate")


def _mean(values: Iterable[Any]) -> float | None:
    v = [abs(float(x)) for x in values if x is not None]
    return float(np.mean(v)) if v else None


def stats(segs: list[Any]) -> Stats:
    """Stats of SegmentOutcome rows (tracking fields read when the evaluation has them)."""
    ok = [s for s in segs if s.success]
    flags = [getattr(s, "success_tracked", None) for s in segs]
    tracked = None if not segs or any(f is None for f in flags) else sum(bool(f) for f in flags)

    def g(name: str) -> float | None:
        return _mean(getattr(s, name, None) for s in ok)

    # ATEs as the evaluation's summary: over the tracks that ran to the segment's end
    ran = [s for s in ok if getattr(s, "track", "") in TRACK_RAN]

    def a(name: str) -> float | None:
        return _mean(getattr(s, name, None) for s in ran)

    return Stats(
        segments=len(segs),
        initialized=len(ok),
        tracked=tracked,
        T_tot=_mean(s.T_tot_s for s in ok),
        grav_lin=g("gravity_deg_linear"),
        vel_lin=g("velocity_mps_linear"),
        scale_lin=g("scale_pct_linear"),
        scale_nl=g("scale_pct_refined"),
        win_ate=(a("win_ate_deg"), a("win_ate_m")),
        traj_ate=(a("traj_ate_deg"), a("traj_ate_m")),
    )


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


# ---------------------------------------------------------------------------- cells
def _decimals(text: str) -> int:
    return len(text.split(".")[1]) if "." in text else 0


def format_cell(paper: str, ours: Any, calibrated: bool = False) -> str:
    """``paper → ours (ratio)``: ours with the paper's decimals, ratio = ours / paper per
    component (``–`` where either is missing); ✓/✗ cells say "same" or "differs"; ``‡``
    marks a calibrated cell. ours None: not run."""
    mark = "‡ " if calibrated else ""
    p = parse_cell(paper)
    if ours is None:
        return f"{mark}{paper} → n/r"
    if isinstance(p, bool):
        o = bool(ours)
        return f"{mark}{paper} → {'✓' if o else '✗'}" + ("" if o == p else " (differs)")
    o = ours if isinstance(ours, tuple) else (ours,)
    if all(x is None for x in o):
        return f"{mark}{paper} → –"
    parts = [x.strip() for x in paper.split("/")]
    shown, ratios = [], []
    for k, (pk, ok) in enumerate(zip(p, o, strict=True)):
        d = _decimals(parts[k])
        shown.append(
            "–" if ok is None else f"{ok:.{d}f}" + ("°" if isinstance(ok, InitOnly) else "")
        )
        ratios.append("–" if ok is None or pk is None or pk == 0 else f"{ok / pk:.2f}")
    return f"{mark}{paper} → {'/'.join(shown)} ({'/'.join(ratios)})"


def markdown_table(
    table: PaperTable,
    ours: dict[tuple[str, str], Any],
    rows: Iterable[str],
    columns: Iterable[str],
    first: str = "",
    extra: dict[str, dict[str, str]] | None = None,
) -> str:
    """The rows x columns of a paper table with our cells (missing key: not run)."""
    columns = list(columns)
    lines = [f"| {first} | " + " | ".join(columns) + " |", "|" + "---|" * (len(columns) + 1)]
    for r in rows:
        cells = []
        for c in columns:
            if extra and c in extra:
                cells.append(extra[c].get(r, "–"))
                continue
            paper = table.cell(r, c) if r in table.rows else "-"
            cells.append(format_cell(paper, ours.get((r, c)), (table.label, r, c) in CALIBRATED))
        lines.append(f"| {r} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- our cells
Results = dict[str, RunResult]


def _stats(res: Results, run: str, method: str, seqs: Iterable[str] | None = None) -> Stats:
    if run not in res:
        raise KeyError(run)
    return stats(res[run].select(method, seqs))


def _per_seq_linear(res: Results, run: str, method: str, seqs: tuple[str, ...]) -> dict:
    """Column -> (gravity, velocity): per sequence, and the mean of the sequences."""
    out = {}
    vals = []
    for q in seqs:
        st = _stats(res, run, method, [q])
        out[PAPER_SEQ[q]] = (st.grav_lin, st.vel_lin)
        vals.append(out[PAPER_SEQ[q]])
    g = [v[0] for v in vals if v[0] is not None]
    v = [v[1] for v in vals if v[1] is not None]
    out["mean"] = (float(np.mean(g)) if g else None, float(np.mean(v)) if v else None)
    return out


def linear_cells(res: Results, rows: dict[str, tuple[str, str]], seqs: tuple[str, ...]) -> dict:
    cells = {}
    for row, (run, method) in rows.items():
        if run not in res:
            continue
        for col, val in _per_seq_linear(res, run, method, seqs).items():
            cells[(row, col)] = val
    return cells


def summary_cells(res: Results, run: str, columns: Iterable[str]) -> dict:
    cells = {}
    if run not in res:
        return cells
    for col in columns:
        if col not in METHOD_OF or METHOD_OF[col] not in res[run].run.methods:
            continue
        st = _stats(res, run, METHOD_OF[col])
        cells[("Win. ATE", col)] = st.win_ate
        cells[("Traj. ATE", col)] = st.traj_ate
        cells[("T_tot", col)] = st.T_tot
        cells[("SR", col)] = st.sr
    return cells


def ablation_row(st: Stats) -> dict[str, Any]:
    """The paper's ablation columns from our stats."""
    return {
        "Grav. Lin. (°)": st.grav_lin, "Vel. Lin. (m/s)": st.vel_lin,
        "Scale Lin. (%)": st.scale_lin, "Scale NL. (%)": st.scale_nl,
        "Win. ATE (°/m)": st.win_ate, "Traj. ATE (°/m)": st.traj_ate,
        "T_tot (s)": st.T_tot, "SR (%)": st.sr,
    }  # fmt: skip


def ablation_cells(res: Results, rows: dict[str, tuple[str, str]]) -> dict:
    cells = {}
    for row, (run, method) in rows.items():
        if run in res:
            for col, v in ablation_row(_stats(res, run, method)).items():
                cells[(row, col)] = v
    return cells


def self_collected_cells(res: Results, run: str = "degraded_2s") -> dict:
    cells = {}
    if run not in res:
        return cells
    table = PAPER["tab:self_collected"]
    for col in table.columns:
        method = METHOD_OF.get(col)
        if method is None or method not in res[run].run.methods:
            continue
        flags = []
        for seq in GROUPS["degraded"]:
            segs = res[run].select(method, [seq])
            if not segs:
                continue
            st = stats(segs)
            ok = (st.tracked if st.tracked is not None else st.initialized) == st.segments
            cells[(seq, col)] = ok
            flags.append(ok)
        if flags:
            cells[("SR (%)", col)] = 100.0 * sum(flags) / len(flags)
    return cells


# ---------------------------------------------------------------------------- ordering
def _order_pairs(values: dict[str, float | None], higher_better: bool) -> dict:
    """(a, b) -> +1 when a is better than b, -1 worse, 0 tied (None values left out)."""
    out = {}
    keys = [k for k, v in values.items() if v is not None]
    for i, a in enumerate(keys):
        for b in keys[i + 1 :]:
            d = values[a] - values[b]
            s = 0 if abs(d) < 1e-9 else (1 if d > 0 else -1)
            out[(a, b)] = s if higher_better else -s
    return out


def failure_digest(atts: list[Any], segs: list[Any], top: int = 3, example: bool = True) -> str:
    """What a method's failed attempts were (measured): counts per reason, one message."""
    failed = [a for a in atts if not a.success]
    first_ok = sum(1 for s in segs if s.success and s.attempts == 1)
    text = f"{len(atts)} attempts, first attempt initialized {first_ok}/{len(segs)} segments"
    if failed:
        reasons = Counter(a.reason for a in failed).most_common(top)
        msg = next((a.message for a in failed if a.reason == reasons[0][0] and a.message), "")
        text += "; failed: " + ", ".join(f"{r} ×{n}" for r, n in reasons)
        if example and msg:
            text += f" (e.g. “{msg[:90]}”)"
    tracks = Counter(getattr(s, "track", "") for s in segs if s.success)
    bad = {k: v for k, v in tracks.items() if k and k != "ok"}
    if bad:
        text += "; tracking: " + ", ".join(f"{k} ×{v}" for k, v in sorted(bad.items()))
    return text


def ordering_notes(
    label: str, paper: dict[str, float], ours: dict[str, float | None], higher_better: bool,
    metric: str, res: RunResult | None,
) -> list[str]:  # fmt: skip
    """Pairs of methods whose order (strict in the paper) is reversed in ours, one line each
    with what the two methods' attempts measured; pairs ours ties, in one line."""
    pp = _order_pairs(paper, higher_better)
    oo = _order_pairs(ours, higher_better)
    notes, ties = [], []
    for (a, b), s in pp.items():
        if s == 0 or (a, b) not in oo or oo[(a, b)] == s:
            continue
        better, worse = (a, b) if s > 0 else (b, a)
        if oo[(a, b)] == 0:
            ties.append(f"{better} > {worse}")
            continue
        line = (f"- {label}, {metric}: the paper has {better} ({paper[better]:g}) ahead of "
                f"{worse} ({paper[worse]:g}); ours {better} {ours[better]:.2f}, "
                f"{worse} {ours[worse]:.2f}.")  # fmt: skip
        if res is not None:
            for m in (better, worse):
                meth = METHOD_OF[m]
                digest = failure_digest(res.attempts_of(meth), res.select(meth), 2, False)
                line += f" {m}: {digest}."
        notes.append(line)
    if ties:
        notes.append(f"- {label}, {metric}: the paper orders, ours ties: {'; '.join(ties)}.")
    return notes


# ---------------------------------------------------------------------------- engine
class Deadline(Exception):
    """The --deadline passed: the run stops; its finished units stay in attempts.csv."""


class PoolEngine:
    """ffinit_core.eval.engine's Engine protocol over one process pool kept for every run
    (LocalEngine starts a pool per call; here each worker keeps its sessions across runs).
    Units go out interleaved over the sequences (segment 0 of each, then 1, ...), so a run
    stopped by the deadline covers every sequence alike; past the deadline no unit is
    started, the running ones are stopped, and ``Deadline`` ends the run."""

    def __init__(self, jobs: int, deadline: float | None = None):
        self.jobs = jobs
        self.deadline = deadline  # time.time() seconds, or None
        self.pool: ProcessPoolExecutor | None = None
        self._lock = threading.Lock()  # two runs' threads may start the pool together
        self.interrupted = False  # set by interrupt(): no unit starts any more

    def __enter__(self) -> PoolEngine:
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.pool is not None:
            self.pool.shutdown(cancel_futures=True)

    def describe(self) -> str:
        return "local" if self.jobs == 1 else f"pool of {self.jobs}"

    def late(self) -> bool:
        return self.deadline is not None and time.time() > self.deadline

    def interrupt(self) -> None:
        """Ctrl-C: end the workers and start no unit of any run again."""
        with self._lock:
            self.interrupted = True
        self._stop()

    def _stop(self) -> None:
        """End the pool's workers now (this engine's own processes, by id)."""
        if self.pool is None:
            return
        for proc in list(getattr(self.pool, "_processes", {}).values()):
            proc.terminate()
        self.pool.shutdown(wait=True, cancel_futures=True)
        self.pool = None

    def map(
        self, work: Callable[[Any], Any], units: Iterable[Any], name: Callable = str
    ) -> Iterator[tuple[Any, Any]]:
        units = sorted(units, key=lambda u: (u.segment.index, u.seq))
        if self.jobs == 1:
            for u in units:
                if self.late():
                    raise Deadline()
                yield u, work(u)
            return
        with self._lock:
            if self.interrupted:
                raise KeyboardInterrupt()
            if self.pool is None:  # first run, or the last one was stopped
                from ffinit_core.session_pool import die_with_owner

                self.pool = ProcessPoolExecutor(self.jobs, mp_context=get_context("spawn"),
                                                initializer=die_with_owner,
                                                initargs=(os.getpid(),))  # fmt: skip
            pending = {self.pool.submit(work, u): u for u in units}
        try:
            while pending:  # polled: the pool may be stopped from another run's thread,
                # and the futures it cancels then never count as done
                left = 1.0 if self.deadline is None else self.deadline - time.time()
                done, _ = wait(pending, timeout=min(1.0, max(0.0, left)),
                               return_when=FIRST_COMPLETED)  # fmt: skip
                for fut in done:
                    yield pending.pop(fut), fut.result()
                if self.interrupted:
                    raise KeyboardInterrupt()
                if self.late() and pending:
                    self._stop()
                    raise Deadline()
        finally:
            for fut in pending:
                fut.cancel()


# ---------------------------------------------------------------------------- running
def _hash(obj: Any) -> str:
    return hashlib.sha1(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:10]


def code_fingerprint(parts: Iterable[str] = ("",), skip: Iterable[str] = ()) -> str:
    """Hash of the core's sources under ``parts`` (sub-paths of ffinit_core/) except those
    under ``skip``: results computed by other code are not reused."""
    core = ROOT / "ffinit_core"
    skip = tuple(core / k for k in skip)
    files = set()
    for part in parts:
        q = core / part
        files |= {q} if q.is_file() else set(q.rglob("*.py"))
    h = hashlib.sha1()
    for q in sorted(f for f in files if not any(f.is_relative_to(k) for k in skip)):
        h.update(q.relative_to(ROOT).as_posix().encode())
        h.update(q.read_bytes())
    return h.hexdigest()[:10]


def _defaults_hash(drop: Iterable[str] = ()) -> str:
    """Hash of the default option values of every dataset profile (``drop``: groups left
    out), standing in for options.py, whose table grows with every feature."""
    from ffinit_core.options import DATASET_PROFILES, resolve_config

    cfgs = {str(d): resolve_config(d).to_dict() for d in (None, *DATASET_PROFILES)}
    cfgs = {d: {k: v for k, v in c.items() if k not in drop} for d, c in cfgs.items()}
    return _hash(cfgs)


#: Core modules that run or explain attempts without changing one's numbers (worker pools,
#: the counterfactual explanation and its tables): left out of the run fingerprint, so that
#: a change there does not recompute hours of runs.
NOT_NUMBERS = ("session_pool.py", "explain", "eval/engine.py", "eval/causes.py")


@functools.cache
def run_fingerprint(track: bool) -> str:
    """What a run's numbers depend on. Initialization only: the core's sources but the
    harness (eval/: it runs the protocol, it does not change an attempt) and tracking
    (track/), with the default options instead of options.py. A tracked run adds track/,
    eval/ and the tracking options. So merging the tracker recomputes the tracked runs only."""
    base = code_fingerprint(skip=("track", "eval", "options", *NOT_NUMBERS))
    base += _defaults_hash(("track",))
    if track:
        base += code_fingerprint(("track", "eval"), skip=NOT_NUMBERS) + _defaults_hash()
    return hashlib.sha1(base.encode()).hexdigest()[:10]


#: What a prediction depends on (the emulator, the rendered sequence, its reading, the
#: model grid): the prediction cache is keyed by these sources only, so a change elsewhere
#: (tracking, the protocol) recomputes the runs but reuses the predictions.
PREDICTION_CODE = ("models", "sim", "io", "camera.py", "types.py")


_SESSIONS: dict[tuple, Any] = {}  # this process's sessions (StridedSource.session)


@dataclass(frozen=True)
class StridedSource(PipelineSource):
    """PipelineSource attempting at every ``every``-th camera frame only (windows still
    take their keyframes from every frame): bounds the cost of methods that never
    initialize on the degraded set (one attempt per frame at 30 Hz, 2 s windows)."""

    every: int = 1

    def session(self, label: str) -> Any:
        """As PipelineSource's, with a prediction cache folder per sequence (each sequence's
        entries together, so one can be deleted alone)."""
        cache = None if self.cache_dir is None else str(Path(self.cache_dir) / label)
        key = (self.seqs.get(label, label), self.data_root, cache)
        if key not in _SESSIONS:
            from ffinit_core.session import open_session

            _SESSIONS[key] = open_session(key[0], self.data_root, cache_dir=cache,
                                          charge_memo_hits=True)  # fmt: skip
        return _SESSIONS[key]

    def frame_times(self, label: str) -> np.ndarray:
        return super().frame_times(label)[:: self.every]

    def params(self) -> dict:
        return {**super().params(), "attempt_every": self.every}


def _tracking_supported() -> bool:
    from ffinit_core.eval.runner import run_protocol

    return "track" in inspect.signature(run_protocol).parameters


def quick_piece(name: str, pieces: Path, progress: bool = True) -> Path:
    """A short piece of sample ``name`` as its own sample folder, rendered (cached)."""
    import yaml

    from ffinit_core.sim.samples import ensure_rendered
    from ffinit_core.sim.spec import load_spec

    spec = load_spec(SAMPLES / name / "spec.yaml")
    traj = dict(spec["trajectory"])
    if traj.get("type") == "replay":
        offset, duration = QUICK_TWIN
        traj["gt_file"] = str((SAMPLES / name / traj["gt_file"]).resolve())
        traj["start_s"] = float(traj.get("start_s", 0.0)) + offset
        spec["duration_s"] = duration
    else:
        spec["duration_s"] = QUICK_DEGRADED_S
    spec["trajectory"] = traj
    folder = pieces / name
    folder.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump(spec, sort_keys=True)
    if not (folder / "spec.yaml").is_file() or (folder / "spec.yaml").read_text() != text:
        from ffinit_core.io.atomic import write_text_atomic

        write_text_atomic(folder / "spec.yaml", text)
    return ensure_rendered(folder, progress=progress)


def sequence_paths(
    names: Iterable[str], quick: bool, work: Path, progress: bool = True
) -> dict[str, str]:
    """label -> folder holding mav0 (rendered now when missing)."""
    import ffinit_core.sim  # noqa: F401 - registers the sample renderer with the catalog
    from ffinit_core.io.catalog import resolve_sequence

    out = {}
    for name in names:
        t0 = time.perf_counter()
        path = quick_piece(name, work / "pieces", progress) if quick else resolve_sequence(name)
        out[name] = str(path)
        dt = time.perf_counter() - t0
        if dt > 2:
            print(f"[reproduce] {name}: rendered in {dt:.0f} s", flush=True)
    return out


def run_dir(base: Path, run: Run) -> Path:
    return base / "runs" / f"{run.name}-{_hash(run.params())}"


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


def make_source(run: Run, seqs: dict[str, str], cache: Path | None) -> StridedSource:
    """The evaluation's attempt source for a run (its sequences by path; ``cache`` None:
    predictions are emulated each time, not stored)."""
    return StridedSource(
        model=f"emulator:{run.model}", overrides=dict(run.overrides),
        cache_dir=None if cache is None else str(cache),
        seqs={q: seqs[q] for q in GROUPS[run.group]}, every=run.attempt_every,
    )  # fmt: skip


def rendered_paths(names: Iterable[str], quick: bool, base: Path) -> dict[str, str] | None:
    """label -> rendered folder, without rendering (None when one is missing)."""
    out = {}
    for name in names:
        path = (base / "pieces" / name if quick else SAMPLES / name) / "render"
        if not (path / "mav0").is_dir():
            return None
        out[name] = str(path)
    return out


def load_partial(folder: Path, run: Run, source: Any, track: bool) -> RunResult | None:
    """The finished units of a run that stopped early (deadline, interrupt), summarized by
    the evaluation's own functions; None when none finished."""
    from ffinit_core.eval.protocol import summarize_segment
    from ffinit_core.eval.runner import plan_units
    from ffinit_core.eval.store import complete_units, read_attempts

    path = folder / "attempts.csv"
    if not path.is_file():
        return None
    done = complete_units(read_attempts(path))
    units = plan_units(source, list(GROUPS[run.group]), list(run.methods), run.segment_s)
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


def compute(run: Run, folder: Path, seqs: dict[str, str], cache: Path | None, engine: Any,
            progress: bool, track: bool) -> RunResult | None:  # fmt: skip
    """run_protocol over the run's sequences (resumes a partial folder), then its tables;
    past the engine's deadline the finished units only (RunResult.planned_segments set)."""
    from ffinit_core.eval.report import write_tables
    from ffinit_core.eval.runner import run_protocol
    from ffinit_core.io.atomic import write_text_atomic

    labels = list(GROUPS[run.group])
    source = make_source(run, seqs, cache)
    kw = {"track": True} if track else {}
    t0 = time.perf_counter()
    try:
        pr = run_protocol(folder, labels, list(run.methods), source, segment_s=run.segment_s,
                          progress=progress, engine=engine, **kw)  # fmt: skip
    except Deadline:
        got = load_partial(folder, run, source, track)
        if got is not None:
            got.wall_s = time.perf_counter() - t0
        return got
    wall = time.perf_counter() - t0
    note = f"reproduce_paper.py run {run.name}: {json.dumps(run.params())}"
    write_tables(folder, pr.segments, pr.attempts, list(run.methods), notes=[note])
    tracked = any(getattr(s, "success_tracked", None) is not None for s in pr.segments)
    meta = {"run": run.name, "params": run.params(), "wall_s": wall, "tracked": tracked,
            "commit": _git("rev-parse", "--short", "HEAD"),
            "computed_units": pr.computed_units, "resumed_units": pr.resumed_units}  # fmt: skip
    write_text_atomic(folder / "done.json", json.dumps(meta, indent=1) + "\n")
    return RunResult(run, pr.segments, pr.attempts, wall, tracked)


# ---------------------------------------------------------------------------- document
def _git(*args: str) -> str:
    try:
        return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True,
                              check=True).stdout.strip()  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return "?"


def _f(x: float | None, fmt: str = ".2f") -> str:
    return "–" if x is None else format(x, fmt)


def summary_rows(res: Results) -> str:
    """SR (or SR_init), T_tot per method on each group: the rows the issue asks to quote."""
    lines = ["| group | method | segments | SR_init (%) | SR (%) | T_tot (s) | paper SR / T_tot |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    paper = {"tumvi_vggt": PAPER["tab:tumvi_summary"], "euroc_vggt": PAPER["tab:euroc_summary"]}
    label = {m: c for c, m in METHOD_OF.items()}
    for run, group in (("tumvi_vggt", "TUM-VI twins"), ("euroc_vggt", "EuRoC twins"),
                       ("degraded_2s", "degraded set (2 s)")):  # fmt: skip
        if run not in res:
            continue
        for m in res[run].run.methods:
            st = _stats(res, run, m)
            sr = "–" if st.tracked is None else _f(st.sr, ".1f")
            if run in paper and label[m] in paper[run].columns:
                t = paper[run]
                ref = f"{t.cell('SR', label[m])} / {t.cell('T_tot', label[m])}"
            elif run == "degraded_2s":
                ref = f"{PAPER['tab:self_collected'].cell('SR (%)', label[m])} / –"
            else:
                ref = "–"
            lines.append(f"| {group} | {label[m]} | {st.segments} | {_f(st.sr_init, '.1f')} | "
                         f"{sr} | {_f(st.T_tot)} | {ref} |")  # fmt: skip
    return "\n".join(lines)


def failure_table(res: Results, run: str) -> str:
    r = res[run]
    label = {m: c for c, m in METHOD_OF.items()}
    lines = ["| method | segments | initialized | attempts | obs | lin | nl | cov | error | "
             "top reasons | tracking outcomes |", "|" + "---|" * 11]  # fmt: skip
    for m in r.run.methods:
        atts, segs = r.attempts_of(m), r.select(m)
        fails = Counter(a.category for a in atts if not a.success)
        reasons = Counter(a.reason for a in atts if not a.success).most_common(3)
        tracks = Counter(getattr(s, "track", "") or "–" for s in segs if s.success)
        lines.append(
            f"| {label[m]} | {len(segs)} | {sum(s.success for s in segs)} | {len(atts)} | "
            + " | ".join(str(fails.get(c, 0)) for c in ("obs", "lin", "nl", "cov", "error"))
            + f" | {', '.join(f'{k} ×{v}' for k, v in reasons) or '–'} | "
            + f"{', '.join(f'{k} ×{v}' for k, v in sorted(tracks.items())) or '–'} |"
        )
    return "\n".join(lines)


def self_collected_notes(res: Results, cells: dict) -> list[str]:
    """Every ✓/✗ cell where ours differs from the paper, with what happened (measured)."""
    run = "degraded_2s"
    if run not in res:
        return []
    table = PAPER["tab:self_collected"]
    notes = []
    for seq in GROUPS["degraded"]:
        for col in table.columns:
            if (seq, col) not in cells or cells[(seq, col)] == parse_cell(table.cell(seq, col)):
                continue
            m = METHOD_OF[col]
            segs, atts = res[run].select(m, [seq]), res[run].attempts_of(m, [seq])
            st = stats(segs)
            what = (f"initialized after {segs[0].attempts} attempts (T_tot {_f(st.T_tot)} s)"
                    if st.initialized else "never initialized")  # fmt: skip
            notes.append(f"- {seq} / {col}: paper {table.cell(seq, col)}, ours "
                         f"{'✓' if cells[(seq, col)] else '✗'}: {what}; "
                         f"{failure_digest(atts, segs)}.")  # fmt: skip
    return notes


def _kept_notes(path: Path) -> str:
    if path.is_file():
        text = path.read_text()
        if NOTES_BEGIN in text and NOTES_END in text:
            return text[text.index(NOTES_BEGIN) : text.index(NOTES_END) + len(NOTES_END)]
    return f"{NOTES_BEGIN}\n{NOTES_END}"


def document(res: Results, info: dict, doc_path: Path) -> str:
    tracked_runs = [name for name, r in res.items() if r.tracked]
    partial = [name for name, r in res.items() if r.planned_segments]
    older = [f"{name} ({r.older_code})" for name, r in res.items() if r.older_code]
    compute_s = sum(r.wall_s for r in res.values() if np.isfinite(r.wall_s))
    tum, eur = GROUPS["tumvi"], GROUPS["euroc"]
    n_checked, problems = info["transcription"]
    out = [
        "# The paper's tables, reproduced on the synthetic twins",
        "",
        *(
            [
                "**Quick mode**: an 11 s piece of every twin (8 s of every degraded sequence), one "
                "segment each: a smoke run of the script, not numbers to compare with the paper.",
                "",
            ]
            if info["mode"] == "quick"
            else []
        ),  # fmt: skip
        f"Generated by `python benchmarks/reproduce_paper.py {info['argv']}` "
        f"({info['mode']}) on {info['date']}, commit {info['commit']}; "
        f"this invocation {info['wall_s'] / 60:.1f} min wall with `--jobs {info['jobs']}`"
        + (", two runs at once" if info.get("overlap", 1) > 1 else "")
        + ", "
        f"the runs' own walls add up to {compute_s / 60:.1f} min "
        f"(a resumed or reused run counts its last computation; two runs computed at once "
        f"both count the time they shared). "
        f"{len(res)} of {len(info['planned'])} planned runs present"
        + (
            f"; **partial** (stopped at the deadline, their finished segments only): "
            f"{', '.join(partial)}."
            if partial
            else "."
        )
        + (
            f" Computed by an older core (`--older`; the commit in brackets): {', '.join(older)}."
            if older
            else ""
        ),
        "",
        "Each cell reads **paper → ours (ours / paper)**, ours printed with the paper's "
        "decimals; a pair a/b has a ratio per component; `–` no value, `n/r` not run. "
        "**‡ calibrated**: the emulator's error parameters were tuned until these came out "
        "(docs/emulator.md: vggt / pi3 linear gravity, velocity and scale errors against the "
        "paper's TUM-VI averages on the room1 sample and twin_room1, LC (1s) against its row "
        "on room1, `blur_pose_gain` against FF's success rate on twin_room1: FF's SR cells "
        "pool that twin with room2 / room3); "
        "**every other cell of ours is a prediction** of the synthetic world (image "
        "formation, twins of the real motions, docs/simulation.md) and the frozen emulator.",
        "",
        f"Ours: `ffinit_core.eval.runner.run_protocol` (the protocol of ffinit-eval, "
        f"docs/evaluation.md) on the twins `{', '.join(tum)}` (the paper's room1-3), "
        f"`{', '.join(eur)}` (V1_01-03) and the degraded set (the self-collected sequences), "
        "10 s segments (the degraded set: one segment per 25 s sequence, 2 s window, as the "
        "paper's one initialization per sequence, attempts at every 3rd frame, i.e. 10 Hz, "
        "to bound the cost of methods that never initialize; its ✓ is the paper's success "
        "over the rest of the sequence, where the paper judged drift by eye), the emulated "
        "model (its predictions cached unless `--no-cache`: an emulated window is cheaper to "
        "predict again than to store). Errors are means of |error| over the "
        "initialized segments, pooled over the group's sequences; a linear table's mean "
        "column is the mean of our three sequences against the mean of the paper's cells "
        "for the same three (the paper's Average is over six). T_tot over the initialized "
        "segments.",
        "",
        "**SR**: in a run that tracks (issue 12's VIO) SR is the paper's: initialized "
        "(converged, covariance recovered) and the VIO started from it stays under 0.5 m "
        "Traj. ATE to the end of the segment; Win. ATE / Traj. ATE are its position ATEs "
        "(ours in m only: the evaluation reports Traj. ATE in ° too, Win. ATE in m only). "
        "**°**: SR_init, the initialization alone (a run that did not track, or tracking "
        "not on main when it ran); its ATE cells are `–`. "
        + (
            f"Runs tracked: {', '.join(tracked_runs)}."
            if tracked_runs
            else "No run tracked: the VIO tracking of issue 12 was not on main; every SR "
            "cell is SR_init."
        )
        + " The ablation runs do not track by design (cost: the VIO runs about in real time, "
        "i.e. ~7 CPU-minutes per configuration and method over the three TUM-VI twins on an "
        "idle core); pass `--track all` to track them.",
        "",
        f"Transcription: {n_checked} rows of the paper's tables checked against "
        f"ff-vio-init.tex" + (f"; **problems**: {problems}" if problems else ", all match."),
        "",
        "## Summary rows",
        "",
        summary_rows(res),
        "",
    ]

    def section(label: str, title: str, body: str, extra: str = "") -> None:
        out.extend([f"## {title} (Tab. {label.removeprefix('tab:')})", "", body, ""])
        if extra:
            out.extend([extra, ""])

    # linear tables
    for label, seqs, run_pre in (("tab:tumvi_linear", tum, "tumvi"),
                                 ("tab:euroc_linear", eur, "euroc")):  # fmt: skip
        t = PAPER[label]
        rows = {"Dong-Si": (f"{run_pre}_vggt", "dongsi"), "Dep.(AB)": (f"{run_pre}_vggt", "dep_ab"),
                "Ours w/o RANSAC": (f"{run_pre}_vggt_noransac", "ff"),
                "Ours": (f"{run_pre}_vggt", "ff")}  # fmt: skip
        section(label, t.title, *_linear_section(t, res, rows, seqs))
    t = PAPER["tab:model_ablation_linear"]
    rows = {"Ours (VGGT)": ("tumvi_vggt", "ff"), "Ours (pi3)": ("tumvi_pi3", "ff")}
    body, extra = _linear_section(t, res, rows, tum)
    section(t.label, t.title, body, extra + " DAv3: no emulator profile (not covered).")
    # summaries
    ordering: list[str] = []
    for label, run in (("tab:tumvi_summary", "tumvi_vggt"), ("tab:euroc_summary", "euroc_vggt")):
        t = PAPER[label]
        cols = [c for c in t.columns if c in METHOD_OF]
        cells = summary_cells(res, run, cols)
        body = markdown_table(t, cells, t.rows, cols)
        miss = [c for c in t.columns if c not in METHOD_OF]
        extra = f"Not covered: {', '.join(miss)} (not registered methods)." if miss else ""
        section(label, t.title, body, extra)
        if run in res:
            for metric, hb in (("SR", True), ("T_tot", False)):
                paper = {c: parse_cell(t.cell(metric, c))[0] for c in cols}
                ours = {c: cells.get((metric, c)) for c in cols}
                untracked = run in res and not res[run].tracked
                name = "SR (ours: SR_init)" if metric == "SR" and untracked else metric
                ordering += ordering_notes(t.title.split(" (")[0], paper, ours, hb, name,
                                           res[run])  # fmt: skip
    # ablations
    t = PAPER["tab:tumvi_ablation"]
    rows = {f"Pts. {k}": (f"tumvi_vggt_K{k}", "ff") for k in (10, 20, 50, 200, 500, 1000)}
    rows |= {"Pts. 100 (Ours)": ("tumvi_vggt", "ff"), "w/o RANSAC": ("tumvi_vggt_noransac", "ff"),
             "Global Scale": ("tumvi_vggt_grid1", "ff"), "LC (1s)": ("tumvi_vggt_w1.0", "lc"),
             "w/ SC": ("tumvi_vggt", "sc")}  # fmt: skip
    section(t.label, t.title, markdown_table(t, ablation_cells(res, rows), t.rows, t.columns),
            "w/o SC (our linear system + a feature VI-BA without the scale constraint) is not a "
            "registered method: not covered.")  # fmt: skip
    t = PAPER["tab:pi3_ablation"]
    rows = {f"Pts. {k}": (f"tumvi_pi3_K{k}", "ff") for k in (20, 50, 200, 500, 1000)}
    rows |= {"Pts. 100": ("tumvi_pi3", "ff"), "w/o RANSAC": ("tumvi_pi3_noransac", "ff"),
             "Global Scale": ("tumvi_pi3_grid1", "ff")}  # fmt: skip
    section(t.label, t.title, markdown_table(t, ablation_cells(res, rows), t.rows, t.columns))
    t = PAPER["tab:window_ablation"]
    rows = {}
    for m, meth in (("Ours (SC)", "sc"), ("Ours (FF)", "ff")):
        for w, run in (("0.5", "tumvi_vggt"), ("1.0", "tumvi_vggt_w1.0"),
                       ("1.5", "tumvi_vggt_w1.5"), ("2.0", "tumvi_vggt_w2.0")):  # fmt: skip
            rows[f"{m} {w}"] = (run, meth)
    body = markdown_table(t, ablation_cells(res, rows), t.rows, t.columns[1:], "window (s)")
    section(t.label, t.title, body)
    # self-collected
    t = PAPER["tab:self_collected"]
    cols = [c for c in t.columns if c in METHOD_OF]
    sc_cells = self_collected_cells(res)
    section(t.label, t.title, markdown_table(t, sc_cells, t.rows, cols),
            "Ours ✓: the method initialized in the sequence's one segment (2 s window)"
            + (", and its track stayed under 0.5 m" if "degraded_2s" in tracked_runs else
               " (SR_init: not tracked)") + ". Not covered: sqrtVINS, DRT.")  # fmt: skip
    if "degraded_2s" in res:
        paper = {c: parse_cell(t.cell("SR (%)", c))[0] for c in cols}
        ours = {c: sc_cells.get(("SR (%)", c)) for c in cols}
        ordering += ordering_notes("Self-collected", paper, ours, True, "SR", None)
    out += ["## Where our ordering differs from the paper's", ""]
    out += ordering or ["- (none among the covered methods)"]
    sc_notes = self_collected_notes(res, sc_cells)
    if sc_notes:
        out += ["", "Self-collected cells that differ:", "", *sc_notes]
    out += ["", "## Failure sources (measured, per run)", ""]
    for run, title in (("tumvi_vggt", "TUM-VI twins"), ("euroc_vggt", "EuRoC twins"),
                       ("degraded_2s", "degraded set, 2 s window")):  # fmt: skip
        if run in res:
            out += [f"### {title}", "", failure_table(res, run), ""]
    out += ["## Runs", "",
            "Segments per method; wall: the run's last computation, start to end (two runs "
            "at once: including the time its units queued behind the other run's).", "",
            "| run | sequences | methods | model | options | tracks | segments | attempts | "
            "wall (s) |", "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for name in info["planned"]:
        run = RUN_BY_NAME[name]
        r = res.get(name)
        opts = ", ".join(f"{k}={v}" for k, v in run.overrides) or "defaults"
        seg = "–" if r is None else str(len(r.segments) // len(run.methods))
        if r is not None and r.planned_segments:
            seg += f" of {r.planned_segments} (partial)"
        att = "–" if r is None else str(len(r.attempts))
        wall = "not run" if r is None else ("–" if not np.isfinite(r.wall_s) else f"{r.wall_s:.0f}")
        tr = "–" if r is None else ("yes" if r.tracked else "no")
        if r is not None and r.older_code:
            wall += f" (older core: {r.older_code})"
        out.append(f"| {name} | {run.group} | {','.join(run.methods)} | {run.model} | {opts} "
                   f"| {tr} | {seg} | {att} | {wall} |")  # fmt: skip
    out += ["", _kept_notes(doc_path), ""]
    return "\n".join(out)


def _linear_section(t: PaperTable, res: Results, rows: dict, seqs: tuple[str, ...]):
    cells = linear_cells(res, rows, seqs)
    cols = [PAPER_SEQ[q] for q in seqs]
    mean_paper = {}
    for r in rows:
        g = [parse_cell(t.cell(r, c)) for c in cols]
        mean_paper[r] = f"{np.mean([x[0] for x in g]):.2f}/{np.mean([x[1] for x in g]):.2f}"
    # the paper's mean over the same three sequences, computed from its cells
    tmp = PaperTable(t.label, t.title, (*cols, "mean"),
                     {r: (*(t.cell(r, c) for c in cols), mean_paper[r]) for r in rows})  # fmt: skip
    body = markdown_table(tmp, cells, rows, tmp.columns)
    miss = [r for r in t.rows if r not in rows]
    extra = (
        f"mean: of the three sequences (the paper's: of its three cells). Columns "
        f"{', '.join(c for c in t.columns if c not in cols and c != 'Average')}: no twin."
    )
    if miss:
        extra += f" Rows not covered: {', '.join(miss)}."
    return body, extra


# ---------------------------------------------------------------------------- main
def _deadline(text: str | None) -> float | None:
    """``HH:MM`` UTC today -> time.time() seconds."""
    if text is None:
        return None
    try:
        hh, mm = (int(x) for x in text.split(":"))
        now = datetime.now(timezone.utc)  # noqa: UP017
        return now.replace(hour=hh, minute=mm, second=0, microsecond=0).timestamp()
    except ValueError:
        raise SystemExit(f"reproduce_paper.py: --deadline {text!r}: expected HH:MM (UTC)") from None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="short pieces of every sequence")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (1)")
    p.add_argument(
        "--work",
        type=Path,
        default=ROOT / "results" / "reproduce",
        help="work dir: runs, prediction cache, pieces (results/reproduce)",
    )
    p.add_argument(
        "--doc",
        type=Path,
        default=None,
        help="output (docs/reproduction.md; --quick: WORK/quick/reproduction.md)",
    )
    p.add_argument(
        "--only",
        action="append",
        default=[],
        metavar="GLOB",
        help="run only runs matching (repeatable); the others are read if done",
    )
    p.add_argument(
        "--track",
        choices=("summary", "all", "none"),
        default="summary",
        help="runs that track (when ffinit-eval can): the summary tables' (default)",
    )
    p.add_argument(
        "--deadline",
        default=None,
        metavar="HH:MM",
        help="UTC time to stop computing: runs still going are reported partial",
    )
    p.add_argument(
        "--run-budget",
        type=float,
        default=None,
        metavar="MIN",
        help="stop each run after MIN minutes (reported partial; resumes next time)",
    )
    p.add_argument(
        "--older",
        action="store_true",
        help="also report runs finished by an older core (flagged with its commit)",
    )
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="emulate predictions each time instead of storing them (~16 MB per window: the "
        "full reproduction's cache outgrew a 66 GB disk)",
    )
    p.add_argument("--no-compute", action="store_true", help="only write the document")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    t_start = time.perf_counter()
    mode = "quick" if args.quick else "full"
    base = args.work / mode
    tracking = _tracking_supported()
    runs = [r if args.track == "summary" else replace(r, track=args.track == "all") for r in RUNS]

    def folder(r: Run) -> Path:
        return run_dir(base / run_fingerprint(r.track and tracking), r)

    doc = args.doc or (base / "reproduction.md" if args.quick else DOC)
    cache = None if args.no_cache else base / "cache" / code_fingerprint(PREDICTION_CODE)
    chosen = [
        r for r in runs if not args.only or any(fnmatch.fnmatch(r.name, g) for g in args.only)
    ]
    res: Results = {}
    for r in runs:  # finished runs are read, whatever --only says
        got = load_done(folder(r), r)
        if got is not None:
            got.older_code = ""
            res[r.name] = got
    todo = [r for r in chosen if r.name not in res and not args.no_compute]
    if args.older:  # runs not computed now, finished by an older core: read, flagged
        for r in runs:
            if r.name not in res and r not in todo:
                got = load_older(base, folder(r), r)
                if got is not None:
                    res[r.name] = got
    for r in runs:  # runs stopped early and not computed now: their finished units
        if r.name in res or r in todo:
            continue
        where = folder(r)
        if not (where / "attempts.csv").is_file() and args.older:
            where = older_partial(base, where)  # the newest one of an older core
        paths = rendered_paths(GROUPS[r.group], args.quick, base)
        if where is not None and (where / "attempts.csv").is_file() and paths is not None:
            got = load_partial(where, r, make_source(r, paths, cache), r.track and tracking)
            if got is not None:
                got.older_code = "" if where == folder(r) else f"core {where.parent.parent.name}"
                res[r.name] = got
    print(f"[reproduce] {mode}: {len(res)} runs done, {len(todo)} to compute; work {base}; "
          f"tracking {'on for the runs that ask' if tracking else 'not available'}",
          flush=True)  # fmt: skip
    info = {
        "argv": " ".join(argv if argv is not None else sys.argv[1:]), "mode": mode,
        "jobs": args.jobs, "commit": _git("rev-parse", "--short", "HEAD"),
        "planned": [r.name for r in RUNS], "transcription": verify_transcription(),
    }  # fmt: skip

    lock = threading.Lock()  # res and the document, shared by the runs' threads

    def write_doc() -> None:
        from ffinit_core.io.atomic import write_text_atomic

        with lock:
            info["date"] = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")  # noqa: UP017
            info["wall_s"] = time.perf_counter() - t_start
            write_text_atomic(doc, document(dict(res), info, doc))

    if todo:
        names = sorted({q for r in todo for q in GROUPS[r.group]})
        seqs = sequence_paths(names, args.quick, base, not args.no_progress)
        deadline = _deadline(args.deadline)
        # Without a deadline or budget two runs go at once: the next run's units queue behind
        # the running one's, so the pool's workers never idle at a run's last unit. A
        # deadline or budget is the engine's (one per run), so those runs go one by one.
        overlap = 2 if args.jobs > 1 and deadline is None and args.run_budget is None else 1
        info["overlap"] = overlap
        with PoolEngine(args.jobs, deadline) as engine:

            def one(r: Run) -> None:  # (two at once only without deadline and budget)
                engine.deadline = deadline
                if engine.late():
                    print(f"[reproduce] deadline passed: {r.name} not run", flush=True)
                    return
                if args.run_budget is not None:
                    end = time.time() + 60.0 * args.run_budget
                    engine.deadline = end if deadline is None else min(deadline, end)
                t0 = time.perf_counter()
                print(f"[reproduce] {r.name} ...", flush=True)
                try:
                    got = compute(r, folder(r), seqs, cache, engine, not args.no_progress,
                                  r.track and tracking)  # fmt: skip
                except Exception as exc:  # noqa: BLE001 - one run's crash never ends the sweep
                    print(f"[reproduce] {r.name} FAILED: {type(exc).__name__}: {exc}",
                          flush=True)  # fmt: skip
                    return
                if got is not None:
                    with lock:
                        res[r.name] = got
                state = ("no segment finished" if got is None else
                         "partial" if got.planned_segments else "done")  # fmt: skip
                print(f"[reproduce] {r.name}: {time.perf_counter() - t0:.0f} s ({state})",
                      flush=True)  # fmt: skip
                write_doc()

            runs = ThreadPoolExecutor(overlap, thread_name_prefix="run")
            try:
                list(runs.map(one, todo))
            except BaseException:  # Ctrl-C: end the workers, so the runs' threads end too
                engine.interrupt()
                raise
            finally:
                runs.shutdown(wait=True, cancel_futures=True)
    write_doc()
    print(f"[reproduce] wrote {doc} ({(time.perf_counter() - t_start) / 60:.1f} min)")
    if info["transcription"][1]:
        print("[reproduce] transcription problems:", *info["transcription"][1], sep="\n  ")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
