"""``python benchmarks/regime_map.py``: plan the map's points, print the cost, compute the
missing runs (each rendering its twins' variants first, resuming its folder), write the
document and its figures."""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import threading
import time
from collections import Counter
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from reproduce.fingerprint import git
from reproduce.paths import ROOT
from reproduce.results import Results, Workspace, compute, read_finished, tracking_supported
from reproduce.schedule import run_all

from ffinit_core.errors import FFInitError
from ffinit_core.methods import method_names
from regime.document import MapData, document
from regime.levels import SWEEP_BY_KEY
from regime.plan import (
    PIECE_OFFSET_S,
    TWINS,
    GroupRun,
    Point,
    group_run,
    parse_params,
    piece,
    plan_points,
    variant_stats,
)
from regime.plan import twin_groups as groups_of

#: Measured costs (CPU seconds, = wall seconds of one idle core) on this 2-core machine, from
#: the smoke runs of 2026-12-25 (issue 27's report): rendering one second of a twin piece
#: (TUM-VI ~0.9, EuRoC ~1.5), and per 10 s segment of one twin with every registered method
#: untracked, and the tracking's extra. The estimate divides by the jobs (at most the
#: cores); a loaded machine is slower (4-6x with four other engineers' jobs that day).
RENDER_S_PER_S = 1.2
EVAL_S_PER_SEGMENT = 9.0
TRACK_S_PER_SEGMENT = 13.0
DOC_EVERY_S = 600.0


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description="The regime map: docs/regimes.md (issue 27).")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (1)")
    p.add_argument("--work", type=Path, default=ROOT / "results" / "regime",
                   help="work dir: runs and the twins' rendered variants (results/regime)")
    p.add_argument("--doc", type=Path, default=ROOT / "docs" / "regimes.md",
                   help="the document (docs/regimes.md); figures go to DOC's folder/figures")
    p.add_argument("--params", default=None, metavar="K1,K2",
                   help=f"sweeps to run ({', '.join(SWEEP_BY_KEY)}; default all)")
    p.add_argument("--levels", type=int, default=None, metavar="N",
                   help="N levels per sweep, spread over its table (default: all)")
    p.add_argument("--segments", type=int, default=3, metavar="N",
                   help="10 s segments per twin (3)")
    p.add_argument("--offset", type=float, default=PIECE_OFFSET_S, metavar="S",
                   help=f"where the pieces start in each twin (s; {PIECE_OFFSET_S:g})")
    p.add_argument("--twins", default=",".join(TWINS),
                   help=f"comma list of TUM-VI / EuRoC twins ({','.join(TWINS)})")
    p.add_argument("--methods", default=",".join(method_names()),
                   help="comma list of registered methods (all)")
    p.add_argument("--no-pair", action="store_true", help="leave out the 2-D map")
    p.add_argument("--no-track", action="store_true", help="no point is tracked (SR_init)")
    p.add_argument("--track-points", default="all", metavar="K1,K2|all",
                   help="sweeps whose points track (all; 'pair' for the 2-D map)")
    p.add_argument("--engine", choices=("local", "ray"), default="local",
                   help="local worker pool (default) or a Ray cluster (runs one at a time)")
    p.add_argument("--ray-address", default=None, help="Ray: auto, HOST:6379, ray://HOST:10001")
    p.add_argument("--keep-renders", action="store_true",
                   help="keep every variant's frames (default: deleted once its runs are done; "
                   "~5.5 MB per second of piece)")
    p.add_argument("--dry-run", action="store_true", help="print the plan and its cost only")
    p.add_argument("--no-compute", action="store_true", help="only write the document")
    p.add_argument("--no-progress", action="store_true")
    return p.parse_args(argv)  # fmt: skip


def tracked(point: Point, args: argparse.Namespace) -> bool:
    if args.no_track:
        return False
    keys = {k.strip() for k in args.track_points.split(",")}
    return "all" in keys or (point.sweep in keys) or ("pair" in keys and "×" in point.sweep)


def plan(args: argparse.Namespace) -> tuple[list[Point], dict, dict[tuple[str, str], GroupRun]]:
    """The points, the groups (-> twins) and each (point label, group)'s run."""
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    bad = [m for m in methods if m not in method_names()]
    if bad or not methods:
        raise SystemExit(f"regime_map.py: --methods {args.methods!r}: registered methods are "
                         f"{', '.join(method_names())}")  # fmt: skip
    if args.segments < 1:
        raise SystemExit(f"regime_map.py: --segments {args.segments}: at least 1")
    points = plan_points(parse_params(args.params), args.levels, not args.no_pair)
    groups = groups_of(t.strip() for t in args.twins.split(",") if t.strip())
    runs = {(p.label, g): group_run(p, g, twins, args.segments, methods, tracked(p, args),
                               args.offset)
            for p in points for g, twins in groups.items()}  # fmt: skip
    return points, groups, runs


def estimate(todo: list[GroupRun], ws: Workspace, args: argparse.Namespace) -> tuple[float, str]:
    """Seconds of wall time the todo runs take (measured costs above), and the breakdown."""
    pieces = ws.base / "pieces"
    renders = {v for gr in todo for v in gr.variants if not _fresh(v.folder(pieces))}
    seg = sum(len(gr.variants) * args.segments for gr in todo)
    tseg = sum(len(gr.variants) * args.segments for gr in todo if gr.run.track and ws.tracking)
    duration = piece(args.segments, args.offset)[1]
    r_s = len(renders) * duration * RENDER_S_PER_S
    e_s = seg * EVAL_S_PER_SEGMENT + tseg * TRACK_S_PER_SEGMENT
    total = (r_s + e_s) / max(1, min(args.jobs, os.cpu_count() or 1))
    text = (f"{len(todo)} runs: {len(renders)} renders of {duration:g} s ({r_s / 60:.0f} min), "
            f"{seg} twin-segments of which {tseg} tracked ({e_s / 60:.0f} min); "
            f"~{total / 60:.0f} min wall with --jobs {args.jobs} on an idle machine, "
            f"load now {_load()}")  # fmt: skip
    return total, text


def _fresh(folder: Path) -> bool:
    from ffinit_core.sim.samples import HASH_FILE, spec_hash

    stamp = folder / "render" / HASH_FILE
    return stamp.is_file() and (folder / "spec.yaml").is_file() and \
        stamp.read_text().strip() == spec_hash(folder)  # fmt: skip


class Writer:
    """The document and figures from the results so far (one thread at a time, at most
    every DOC_EVERY_S unless forced)."""

    def __init__(self, args, points, groups, runs, res: Results, info: dict):
        self.args, self.points, self.groups, self.runs = args, points, groups, runs
        self.res, self.info = res, info
        self.lock = threading.Lock()
        self.last = 0.0

    def add(self, name: str, got: Any) -> None:
        with self.lock:
            self.res[name] = got

    def write(self, force: bool = False) -> None:
        from ffinit_core.io.atomic import write_text_atomic
        from regime.figures import write_figures

        with self.lock:
            if not force and time.time() - self.last < DOC_EVERY_S:
                return
            self.last = time.time()
            data = self.data()
            folder = self.args.doc.parent / "figures"
            figs = write_figures(data, folder, "figures")
            write_text_atomic(self.args.doc, document(data, figs))

    def data(self) -> MapData:
        segs, images = {}, {}
        pieces = self.args.work / "pieces"
        for (label, g), gr in self.runs.items():
            r = self.res.get(gr.run.name)
            if r is not None:
                segs[(label, g)] = {m: r.select(m) for m in gr.run.methods}
                got = [variant_stats(v.folder(pieces)) for v in gr.variants]
                if got and all(got):
                    images[(label, g)] = {k: sum(x[k] for x in got) / len(got) for k in got[0]}
        methods = next(iter(self.runs.values())).run.methods
        self.info.update(
            date=datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),  # noqa: UP017
            wall_s=time.perf_counter() - self.info["t0"], load=_load(),
            done=sum(1 for k in self.runs if k in segs), planned=len(self.runs),
            runs_wall_s=sum(r.wall_s for r in self.res.values() if r.wall_s == r.wall_s),
        )  # fmt: skip
        return MapData(self.points, self.groups, methods, segs, self.info, images)


def _load() -> str:
    return "/".join(f"{x:.1f}" for x in os.getloadavg())


def compute_todo(todo: list[GroupRun], ws: Workspace, args, out: Writer) -> None:
    pieces = ws.base / "pieces"
    users = Counter(v for gr in todo for v in gr.variants)
    lock = threading.Lock()

    def one(gr: GroupRun, engine: Any) -> None:
        from ffinit_core.sim.variants import render_variant

        t0 = time.perf_counter()
        name = gr.run.name
        try:
            paths = {v.twin: str(render_variant(v.spec(), v.folder(pieces), not args.no_progress))
                     for v in gr.variants}  # fmt: skip
            for v in gr.variants:
                variant_stats(v.folder(pieces))  # measured while the frames exist
            print(f"[regime] {name}: {len(paths)} twins ready in {time.perf_counter() - t0:.0f}"
                  " s", flush=True)  # fmt: skip
            got = compute(ws, gr.run, paths, engine, not args.no_progress, script="regime_map.py")
        except Exception as exc:  # noqa: BLE001 - one run's crash never ends the map
            print(f"[regime] {name} FAILED: {type(exc).__name__}: {exc}", flush=True)
            return
        if got is not None:
            out.add(name, got)
        print(f"[regime] {name}: {time.perf_counter() - t0:.0f} s", flush=True)
        if not args.keep_renders and got is not None and not got.planned_segments:
            with lock:
                for v in gr.variants:
                    users[v] -= 1
                    if users[v] <= 0:
                        shutil.rmtree(v.folder(pieces) / "render", ignore_errors=True)
        out.write()

    if args.engine == "ray":
        from ffinit_core.eval.engine import RayEngine

        with RayEngine(args.ray_address, jobs=args.jobs) as engine:
            for gr in todo:
                one(gr, engine)
    else:
        run_all(todo, one, args.jobs, name=lambda gr: gr.run.name)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    t0 = time.perf_counter()
    try:
        points, groups, runs = plan(args)
    except FFInitError as exc:
        raise SystemExit(f"regime_map.py: {exc}") from None
    ws = Workspace(args.work, groups, False, tracking_supported(), None)
    unique = {gr.run.name: gr for gr in runs.values()}
    res = read_finished(ws, [gr.run for gr in unique.values()])
    todo = [gr for n, gr in unique.items() if n not in res and not args.no_compute]
    # the runs of one level's groups together, the model sweep's (no render) first
    todo.sort(key=lambda gr: (gr.variants[0].world != (), gr.run.name))
    _, cost = estimate(todo, ws, args)
    print(f"[regime] {len(points)} points x {len(groups)} groups = {len(runs)} cells, "
          f"{len(unique)} distinct runs, {len(res)} done; to compute: {cost}", flush=True)
    if args.dry_run:
        return 0
    info = {"argv": " ".join(argv if argv is not None else sys.argv[1:]), "jobs": args.jobs,
            "commit": git("rev-parse", "--short", "HEAD"), "segments": args.segments,
            "offset": args.offset, "t0": t0,
            "tracked": "none" if args.no_track or not ws.tracking else args.track_points,
            }  # fmt: skip
    out = Writer(args, points, groups, runs, res, info)
    if todo:
        compute_todo(todo, ws, args, out)
    out.write(force=True)
    print(f"[regime] wrote {args.doc} ({(time.perf_counter() - t0) / 60:.1f} min)")
    return 0
