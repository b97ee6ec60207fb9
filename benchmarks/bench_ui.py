"""UI latency: a parameter change -> both views updated (viser scene + status, Rerun flushed).

    python benchmarks/bench_ui.py [--seq room1] [--changes 20] [--no-rerun-server]
           [--against REV [--rounds 3]]

Drives the real panel in-process (set a handle value, as a browser callback would) and
measures until the worker has redrawn the viser scene and status and the Rerun stream has
been flushed to the viewer's gRPC server (the ``rerun`` binary, as ffinit-viz runs it).
Two cases: parameter changes on the same window (K, grid n, threshold, RANSAC: the model's
prediction is reused) and window changes (slider: a new prediction). Prints medians, the
90th percentile and the ratio to the 300 ms target (DESIGN.md §10).

--against REV checks REV out in a temporary git worktree and runs each tree's own copy of
this benchmark (its own panel and session API) as a subprocess on its own code, old and new
in alternation for --rounds rounds (old, new, new, old, ...: drift of a loaded machine
falls on both), then prints per case the median over rounds of the runs' medians, old and
new, and the ratio new / old (issue 16: a parameter change <= 1.0x).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import statistics
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TARGET_MS = 300.0
ROOT = Path(__file__).resolve().parents[1]
CASES = (
    "parameter change, same window",
    "window change (new prediction)",
    "  of which the attempt itself",
)
#: issue 16: a UI parameter change at most this x the old code's
RATIO_TARGET = 1.0


def _run_tree(tree: Path, argv: list[str]) -> dict[str, float]:
    """Medians per case of one run of tree's own bench_ui.py on tree's code only."""
    import os
    import re
    import subprocess

    # the editable install's finder would supply modules missing in an old tree: drop it
    boot = ("import runpy, sys; sys.meta_path[:] = [f for f in sys.meta_path if 'editable' "
            "not in getattr(f, '__name__', type(f).__name__).lower()]; "
            "sys.argv = sys.argv[1:]; "
            "runpy.run_path(sys.argv[0], run_name='__main__')")  # fmt: skip
    script = str(tree / "benchmarks" / "bench_ui.py")
    out = subprocess.run([sys.executable, "-c", boot, script, *argv], cwd=tree, check=True,
                         env={**os.environ, "PYTHONPATH": str(tree)}, capture_output=True,
                         text=True).stdout  # fmt: skip
    medians = {}
    for case in CASES:
        m = re.search(re.escape(case) + r"\s+n=\s*\d+\s+median\s+([\d.]+) ms", out)
        if m is None:
            raise RuntimeError(f"{script}: no '{case.strip()}' line in its output:\n{out}")
        medians[case] = float(m.group(1))
    return medians


def against(rev: str, rounds: int, argv: list[str]) -> int:
    """Old (rev) and new (this tree) in alternation, each its own bench_ui.py."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_speed import old_tree

    runs: dict[str, list[dict[str, float]]] = {"old": [], "new": []}
    with old_tree(rev, "ffinit-bench-ui-") as tree:
        for r in range(rounds):
            order = [("old", tree), ("new", ROOT)]
            for name, root in order if r % 2 == 0 else order[::-1]:
                runs[name].append(_run_tree(root, argv))
    print(f"old = {rev}, new = working tree, {rounds} rounds alternated, bench_ui.py "
          f"{' '.join(argv)}; medians over rounds of each run's median, ms")  # fmt: skip
    print(f"  {'case':<34}{'old':>9}{'new':>9}{'new/old':>9}")
    for case in CASES:
        a = statistics.median(run[case] for run in runs["old"])
        b = statistics.median(run[case] for run in runs["new"])
        print(f"  {case:<34}{a:>9.1f}{b:>9.1f}{b / a:>9.2f}")
    a = statistics.median(run[CASES[0]] for run in runs["old"])
    b = statistics.median(run[CASES[0]] for run in runs["new"])
    verdict = "holds" if b / a <= RATIO_TARGET else "MISSED"
    print(f"parameter change new / old {b / a:.2f} (target <= {RATIO_TARGET:g}: {verdict})")
    return 0


def main() -> int:
    import rerun as rr
    import viser

    from app.caches import app_session
    from app.cli_viz import rerun_urls, start_rerun_server
    from app.net import free_ports
    from app.recording import RecordingBook, new_stream
    from app.rerun_sink import RerunSink
    from app.viser_panel import VizPanel
    from ffinit_core.camera import model_grid_for
    from ffinit_core.session import load_sequence
    from layouts.blueprints import overview

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seq", default="room1")
    ap.add_argument("--model", default="vggt")
    ap.add_argument("--changes", type=int, default=20)
    ap.add_argument("--window", type=int, default=40)
    ap.add_argument("--no-rerun-server", action="store_true", help="Rerun into memory instead")
    ap.add_argument("--against", help="git revision of the old code (tag, commit)")
    ap.add_argument("--rounds", type=int, default=3, help="--against: runs of each tree")
    args = ap.parse_args()
    if args.against:
        argv = ["--seq", args.seq, "--model", args.model, "--changes", str(args.changes),
                "--window", str(args.window)]  # fmt: skip
        argv += ["--no-rerun-server"] if args.no_rerun_server else []
        return against(args.against, args.rounds, argv)

    seq = load_sequence(args.seq)
    grid = model_grid_for(seq)
    book = RecordingBook()
    rec = new_stream(book.recording_id)
    proc = None
    if args.no_rerun_server:
        rec.memory_recording()
    else:
        gp, wp = free_ports(2)
        proc = start_rerun_server("127.0.0.1", gp, wp)
        rec.set_sinks(rr.GrpcSink(rerun_urls("127.0.0.1", gp, wp)[0]), default_blueprint=overview())
    sink = RerunSink(rec, sequence=seq, grid=grid, book=book)
    session = app_session(seq, base={"model": args.model})
    done = threading.Event()

    def applied(_outcome) -> None:
        rec.flush()  # the Rerun view has the data once the stream is flushed to the server
        done.set()

    with contextlib.redirect_stdout(io.StringIO()):
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    panel = VizPanel(
        server,
        session,
        sink=sink,
        book=book,
        window_index=args.window,
        overview=False,
        on_applied=applied,
    )
    try:

        def timed(change) -> float:
            panel.wait_idle(60)
            done.clear()
            t0 = time.perf_counter()
            change()
            if not done.wait(60):
                raise RuntimeError("no update within 60 s")
            return (time.perf_counter() - t0) * 1e3

        timed(panel.request_run)  # warm-up: model built, first prediction

        def change_to(handle, options):
            # viser calls callbacks only when the value changes: pick one that differs; a
            # number field is read after the user's typing pause (TYPING_S), which is not
            # the panel's latency: read it at once
            value = next(v for v in options if str(v) != str(handle.value))

            def change() -> None:
                handle.value = value
                panel.flush_controls()

            return change

        same_window = []
        changes = [
            (panel.h_K, (60, 150)),
            (panel.h_grid_n, (2, 4)),
            (panel.h_ransac_threshold, (0.025, 0.035)),
            (panel.h_ransac, (False, True)),
        ]
        for k in range(args.changes):
            handle, options = changes[k % len(changes)]
            same_window.append(timed(change_to(handle, options)))
        new_window = []
        for k in range(args.changes):
            new_window.append(
                timed(lambda k=k: setattr(panel.h_window, "value", args.window + 1 + k))
            )
        summaries = list(panel.history.summaries)[1:]
        attempt_ms = [s.attempt_ms if s.attempt_ms is not None else float("nan") for s in summaries]
    finally:
        panel.close()
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()
        rec.flush()
        rec.disconnect()
        if proc is not None:
            proc.terminate()
            proc.wait(timeout=10)

    def report(name: str, xs: list[float]) -> None:
        med = statistics.median(xs)
        p90 = sorted(xs)[int(0.9 * (len(xs) - 1))]
        print(
            f"{name:34s} n={len(xs):3d}  median {med:7.1f} ms  p90 {p90:7.1f} ms  "
            f"median/target {med / TARGET_MS:5.2f}"
        )

    print(
        f"sequence {seq.name} ({args.model}), rerun {'memory' if proc is None else 'gRPC server'}"
    )
    report("parameter change, same window", same_window)
    report("window change (new prediction)", new_window)
    report("  of which the attempt itself", attempt_ms)
    return 0


if __name__ == "__main__":
    sys.exit(main())
