"""UI latency: a parameter change -> both views updated (viser scene + status, Rerun flushed).

    python benchmarks/bench_ui.py [--seq room1] [--changes 20] [--no-rerun-server]

Drives the real panel in-process (set a handle value, as a browser callback would) and
measures until the worker has redrawn the viser scene and status and the Rerun stream has
been flushed to the viewer's gRPC server (the ``rerun`` binary, as ffinit-viz runs it).
Two cases: parameter changes on the same window (K, grid n, threshold, RANSAC: the model's
prediction is reused) and window changes (slider: a new prediction). Prints medians, the
90th percentile and the ratio to the 300 ms target (DESIGN.md §10).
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


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main() -> int:
    import rerun as rr
    import viser

    from app.cli_viz import rerun_urls, start_rerun_server
    from app.recording import RecordingBook, new_stream
    from app.rerun_sink import RerunSink
    from app.viser_panel import VizPanel
    from ffinit_core.camera import model_grid_for
    from ffinit_core.session import InitializerSession, load_sequence
    from layouts.blueprints import overview

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seq", default="room1")
    ap.add_argument("--model", default="vggt")
    ap.add_argument("--changes", type=int, default=20)
    ap.add_argument("--window", type=int, default=40)
    ap.add_argument("--no-rerun-server", action="store_true", help="Rerun into memory instead")
    args = ap.parse_args()

    seq = load_sequence(args.seq)
    grid = model_grid_for(seq)
    book = RecordingBook()
    rec = new_stream(book.recording_id)
    proc = None
    if args.no_rerun_server:
        rec.memory_recording()
    else:
        gp, wp = _free_port(), _free_port()
        proc = start_rerun_server("127.0.0.1", gp, wp)
        rec.set_sinks(rr.GrpcSink(rerun_urls("127.0.0.1", gp, wp)[0]), default_blueprint=overview())
    sink = RerunSink(rec, sequence=seq, grid=grid, book=book)
    session = InitializerSession(seq, base={"model": args.model})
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
            # viser calls callbacks only when the value changes: pick one that differs
            value = next(v for v in options if v != handle.value)
            return lambda: setattr(handle, "value", value)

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
