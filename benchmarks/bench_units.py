"""One evaluation unit of each expensive reproduction run, old and new code, in one
invocation: its CPU time, and whether its attempts come out the same.

    python benchmarks/bench_units.py --against main [--runs degraded_2s,tumvi_vggt_w2.0]
           [--unit middle|first|all|N] [--seq NAME]

A unit is what the reproduction's pool computes (``ffinit_core.eval.runner.run_unit``: one
segment of one sequence, every method of the run attempting frame by frame, each success
tracked when the run tracks); here the middle (or --unit) segment of the group's first
rendered sequence (or --seq), so that only that sequence must be rendered. Each tree (REV in a
temporary git worktree, as bench_speed.py) computes the same unit of every run in its own
worker process, with the run's source as ``benchmarks/reproduce`` builds it with
``--no-cache`` (the emulated prediction made each time), the kernels loaded and the
sequence read first, untimed. Printed per run: the unit, process CPU seconds old / new (all
threads), new / old, and the number of attempt records whose outcome (success, failure
reason, refined gravity error, tracking result) differs.

The estimate: the reproduction's time scales with the CPU of its units. With the CPU share
of each run in the last complete reproduction (SHARES: docs/reproduction.md's notes, the
fourth run: 59 min 23 s wall with --jobs 2 on an idle 2-core machine) the new total is
sum(share x new/old) x 59.4 min; runs not measured keep their share (ratio 1).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_RUNS = ("degraded_2s", "tumvi_vggt_w1.0", "tumvi_vggt_w1.5", "tumvi_vggt_w2.0",
                "tumvi_vggt", "euroc_vggt", "tumvi_vggt_K10")  # fmt: skip
#: Seconds charged to each run in the fourth complete reproduction (docs/reproduction.md,
#: "Where the time goes": the attempts' and tracking's own times, which count a shared track
#: or prediction for each method that uses it); "other" is the K / RANSAC / grid / pi3 runs.
CHARGED_S = {"degraded_2s": 2927, "tumvi_vggt_w1.0": 660, "tumvi_vggt_w1.5": 1309,
             "tumvi_vggt_w2.0": 1481, "euroc_vggt": 1024, "tumvi_vggt": 776,
             "tumvi_vggt_K10": 480, "other": 200}  # fmt: skip
LAST_WALL_MIN = 59.4


# ---------------------------------------------------------------------- worker (either tree)
def _worker(tree: Path) -> None:
    """Answer {"run", "unit"} lines with {"cpu_s", "wall_s", "unit", "outcomes"} lines."""

    def editable(finder: object) -> bool:  # only this tree's code (as bench_speed's worker)
        return "editable" in getattr(finder, "__name__", type(finder).__name__).lower()

    sys.meta_path[:] = [f for f in sys.meta_path if not editable(f)]
    sys.path.insert(0, str(tree / "benchmarks"))
    from reproduce.results import tracking_supported
    from reproduce.runs import GROUPS, RUN_BY_NAME

    import ffinit_core.pipeline  # noqa: F401 - every kernel module (new code)
    import ffinit_core.sim  # noqa: F401 - registers the sample renderer
    from ffinit_core.eval.runner import plan_units, run_unit
    from ffinit_core.eval.source import PipelineSource
    from ffinit_core.io.catalog import resolve_sequence

    try:
        from ffinit_core import jit

        jit.warm()
    except ImportError:  # the code before the compiled kernels
        pass
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        req = json.loads(line)
        run = RUN_BY_NAME[req["run"]]
        group = GROUPS[run.group]
        rendered = [q for q in group if (tree / "sample_data" / q / "render" / "mav0").is_dir()]
        labels = [req["seq"] or (rendered or group)[0]]  # one sequence: only it is rendered
        source = PipelineSource(
            model=f"emulator:{run.model}", overrides=dict(run.overrides), cache_dir=None,
            seqs={q: str(resolve_sequence(q)) for q in labels}, frame_stride=run.attempt_every,
            cache_per_sequence=True,
        )  # fmt: skip
        units = plan_units(source, labels, list(run.methods), run.segment_s)
        pick = req["unit"]
        if pick == "all":
            picked = list(range(len(units)))
        else:
            picked = [len(units) // 2 if pick == "middle" else 0 if pick == "first" else int(pick)]
        source.session(labels[0])  # the sequence read before the clock starts
        track = run.track and tracking_supported()
        c0, w0 = time.process_time(), time.perf_counter()
        recs = [r for k in picked for r in run_unit(source, units[k], None, track=track)]
        cpu, wall = time.process_time() - c0, time.perf_counter() - w0
        unit, k = units[picked[0]], picked[0]
        outcomes = [[r.method, int(r.t_new_ns), bool(r.success), r.reason,
                     None if r.gravity_deg_refined is None else round(r.gravity_deg_refined, 6),
                     r.track] for r in recs]  # fmt: skip
        name = (f"{unit.seq} segment {unit.segment.index} ({k + 1}/{len(units)})"
                if len(picked) == 1 else f"{unit.seq}, all {len(units)} segments")  # fmt: skip
        print(json.dumps({"cpu_s": cpu, "wall_s": wall, "unit": name, "units": len(units),
                          "outcomes": outcomes}), flush=True)  # fmt: skip


# ---------------------------------------------------------------------- driver
def _json_worker() -> type:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_speed import JsonWorker

    return JsonWorker


class Worker(_json_worker()):
    close_timeout_s = 60

    def __init__(self, tree: Path):
        env = {**os.environ, "PYTHONPATH": str(tree)}
        cmd = [sys.executable, str(ROOT / "benchmarks" / "bench_units.py"), "--worker",
               str(tree)]  # fmt: skip
        self.proc = subprocess.Popen(cmd, cwd=tree, env=env, stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True)  # fmt: skip
        json.loads(self.proc.stdout.readline())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--against", help="git revision of the old code")
    ap.add_argument("--runs", default=",".join(DEFAULT_RUNS))
    ap.add_argument("--unit", default="middle", help="middle, first, all or an index")
    ap.add_argument("--seq", help="the runs' sequence (default: each group's first rendered)")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        _worker(Path(args.worker))
        return 0
    if not args.against:
        ap.error("--against REV is required")
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_speed import old_tree

    runs = [r for r in args.runs.split(",") if r]
    rows = []
    load = [os.getloadavg()[0]]
    with old_tree(args.against, "ffinit-bench-units-") as tree:
        old, new = Worker(tree), Worker(ROOT)
        for k, run in enumerate(runs):
            order = [("old", old), ("new", new)] if k % 2 == 0 else [("new", new), ("old", old)]
            got = {name: w.ask(run=run, unit=args.unit, seq=args.seq) for name, w in order}
            diff = sum(a != b for a, b in zip(got["old"]["outcomes"], got["new"]["outcomes"],
                                              strict=False))  # fmt: skip
            diff += abs(len(got["old"]["outcomes"]) - len(got["new"]["outcomes"]))
            rows.append((run, got, diff))
            print(f"  {run}: {got['new']['unit']}: CPU {got['old']['cpu_s']:.1f} / "
                  f"{got['new']['cpu_s']:.1f} s, {len(got['new']['outcomes'])} attempts, "
                  f"{diff} differ", flush=True)  # fmt: skip
            load.append(os.getloadavg()[0])
        old.close()
        new.close()
    print(
        f"\none unit ({args.unit}) per run, old = {args.against}, new = working tree; "
        f"process CPU s; load average {min(load):.1f}-{max(load):.1f}"
    )
    print(f"  {'run':<18}{'unit':<34}{'old':>8}{'new':>8}{'new/old':>9}{'differ':>8}")
    ratio = {}
    for run, got, diff in rows:
        a, b = got["old"]["cpu_s"], got["new"]["cpu_s"]
        ratio[run] = b / a if a > 0 else float("nan")
        print(f"  {run:<18}{got['new']['unit']:<34}{a:>8.1f}{b:>8.1f}{ratio[run]:>9.2f}"
              f"{diff:>8d}")  # fmt: skip
    total = sum(CHARGED_S.values())
    est = sum(s * ratio.get(run, 1.0) for run, s in CHARGED_S.items()) / total
    print(
        f"\nestimate: {est:.2f} x the last complete reproduction = {est * LAST_WALL_MIN:.0f} "
        f"min on the idle 2-core machine (runs not measured at 1.00; shares: CHARGED_S)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
