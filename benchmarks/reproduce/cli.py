"""``python benchmarks/reproduce_paper.py``: read the finished runs, compute the chosen ones
that are missing (resuming their folders), and write the document after every run."""

from __future__ import annotations

import argparse
import fnmatch
import sys
import threading
import time
from dataclasses import replace
from datetime import datetime, timezone
from pathlib import Path

from paper_tables import verify_transcription

from ffinit_core.eval.engine import LocalEngine
from reproduce.document import document
from reproduce.fingerprint import PREDICTION_CODE, code_fingerprint, git
from reproduce.paths import DOC, ROOT
from reproduce.results import (
    Results,
    Workspace,
    compute,
    read_finished,
    read_unfinished,
    tracking_supported,
)
from reproduce.runs import GROUPS, RUNS, Run
from reproduce.schedule import run_all, runs_at_once
from reproduce.sequences import sequence_paths

DESCRIPTION = (
    "The paper's tables side by side with ours: writes docs/reproduction.md (issue 14 part 5)."
)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=DESCRIPTION)
    p.add_argument("--quick", action="store_true", help="short pieces of every sequence")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (1)")
    p.add_argument("--work", type=Path, default=ROOT / "results" / "reproduce",
                   help="work dir: runs, prediction cache, pieces (results/reproduce)")
    p.add_argument("--doc", type=Path, default=None,
                   help="output (docs/reproduction.md; --quick: WORK/quick/reproduction.md)")
    p.add_argument("--only", action="append", default=[], metavar="GLOB",
                   help="run only runs matching (repeatable); the others are read if done")
    p.add_argument("--track", choices=("summary", "all", "none"), default="summary",
                   help="runs that track (when ffinit-eval can): the summary tables' (default)")
    p.add_argument("--deadline", default=None, metavar="HH:MM",
                   help="UTC time to stop computing: runs still going are reported partial")
    p.add_argument("--run-budget", type=float, default=None, metavar="MIN",
                   help="stop each run after MIN minutes (reported partial; resumes next time)")
    p.add_argument("--older", action="store_true",
                   help="also report runs finished by an older core (flagged with its commit)")
    p.add_argument("--no-cache", action="store_true",
                   help="emulate predictions each time instead of storing them (~16 MB per "
                   "window: the full reproduction's cache outgrew a 66 GB disk)")
    p.add_argument("--no-compute", action="store_true", help="only write the document")
    p.add_argument("--no-progress", action="store_true")
    return p.parse_args(argv)  # fmt: skip


def deadline_of(text: str | None) -> float | None:
    """``HH:MM`` UTC today -> time.time() seconds."""
    if text is None:
        return None
    try:
        hh, mm = (int(x) for x in text.split(":"))
        now = datetime.now(timezone.utc)  # noqa: UP017
        return now.replace(hour=hh, minute=mm, second=0, microsecond=0).timestamp()
    except ValueError:
        raise SystemExit(f"reproduce_paper.py: --deadline {text!r}: expected HH:MM (UTC)") from None


def workspace(args: argparse.Namespace) -> Workspace:
    """work/<mode>, the prediction cache keyed by the prediction code (unless --no-cache)."""
    base = args.work / ("quick" if args.quick else "full")
    cache = None if args.no_cache else base / "cache" / code_fingerprint(PREDICTION_CODE)
    return Workspace(base, GROUPS, args.quick, tracking_supported(), cache)


def planned_runs(args: argparse.Namespace) -> tuple[list[Run], list[Run]]:
    """Every run (--track applied) and the ones --only chooses."""
    runs = [r if args.track == "summary" else replace(r, track=args.track == "all") for r in RUNS]
    chosen = [
        r for r in runs if not args.only or any(fnmatch.fnmatch(r.name, g) for g in args.only)
    ]
    return runs, chosen


class DocWriter:
    """Writes the document from the results so far (from any run's thread, one at a time)."""

    def __init__(self, res: Results, info: dict, doc: Path, t_start: float):
        self.res, self.info, self.doc, self.t_start = res, info, doc, t_start
        self.lock = threading.Lock()  # res and the document, shared by the runs' threads

    def add(self, name: str, got: object) -> None:
        with self.lock:
            self.res[name] = got

    def write(self) -> None:
        from ffinit_core.io.atomic import write_text_atomic

        with self.lock:
            self.info["date"] = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")  # noqa: UP017
            self.info["wall_s"] = time.perf_counter() - self.t_start
            write_text_atomic(self.doc, document(dict(self.res), self.info, self.doc))


def compute_todo(todo: list[Run], ws: Workspace, args: argparse.Namespace, out: DocWriter) -> None:
    """The runs to compute, their sequences rendered first; the document after each."""
    names = sorted({q for r in todo for q in ws.labels(r)})
    paths = sequence_paths(names, args.quick, ws.base, not args.no_progress)
    deadline = deadline_of(args.deadline)
    out.info["overlap"] = runs_at_once(args.jobs, deadline, args.run_budget)

    def one(r: Run, engine: LocalEngine) -> None:
        t0 = time.perf_counter()
        print(f"[reproduce] {r.name} ...", flush=True)
        try:
            got = compute(ws, r, paths, engine, not args.no_progress)
        except Exception as exc:  # noqa: BLE001 - one run's crash never ends the sweep
            print(f"[reproduce] {r.name} FAILED: {type(exc).__name__}: {exc}", flush=True)
            return
        if got is not None:
            out.add(r.name, got)
        state = ("no segment finished" if got is None else
                 "partial" if got.planned_segments else "done")  # fmt: skip
        print(f"[reproduce] {r.name}: {time.perf_counter() - t0:.0f} s ({state})", flush=True)
        out.write()

    run_all(todo, one, args.jobs, deadline, args.run_budget)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    t_start = time.perf_counter()
    ws = workspace(args)
    mode = "quick" if args.quick else "full"
    runs, chosen = planned_runs(args)
    doc = args.doc or (ws.base / "reproduction.md" if args.quick else DOC)
    res = read_finished(ws, runs)  # finished runs are read, whatever --only says
    todo = [r for r in chosen if r.name not in res and not args.no_compute]
    read_unfinished(ws, runs, res, todo, args.older)
    print(f"[reproduce] {mode}: {len(res)} runs done, {len(todo)} to compute; work {ws.base}; "
          f"tracking {'on for the runs that ask' if ws.tracking else 'not available'}",
          flush=True)  # fmt: skip
    info = {
        "argv": " ".join(argv if argv is not None else sys.argv[1:]), "mode": mode,
        "jobs": args.jobs, "commit": git("rev-parse", "--short", "HEAD"),
        "planned": [r.name for r in RUNS], "transcription": verify_transcription(),
    }  # fmt: skip
    out = DocWriter(res, info, doc, t_start)
    if todo:
        compute_todo(todo, ws, args, out)
    out.write()
    print(f"[reproduce] wrote {doc} ({(time.perf_counter() - t_start) / 60:.1f} min)")
    if info["transcription"][1]:
        print("[reproduce] transcription problems:", *info["transcription"][1], sep="\n  ")
    return 0
