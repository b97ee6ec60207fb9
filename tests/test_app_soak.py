"""Soak: 300 window changes through the viser panel's worker keep the process's memory bounded.

As the app runs: the real pipeline on the room1 sample (vggt emulator, K = 30 to keep each
attempt cheap but real), the real RerunSink with the app's RecordingBook (its default
bounds) and a live stream into a memory recording that is drained after every attempt, as
the app's gRPC sink hands its data to the viewer's server. The window moves forward by one
per change (scrubbing), so every attempt is a new prediction (no memo hit). The warm-up
fills the bounded caches first. This test measures memory (RSS from /proc/self/status,
after gc), not time.

Measured here: 560 MB after warm-up, 666 MB after 300 changes (+0.7 MB per attempt while
the book fills its 200 attempts of point clouds and images, then ~0.15 MB: the light ops it
keeps up to MAX_OPS). Before the panel kept only its current attempt the same run grew by
17 MB per attempt (593 MB after warm-up, 5.7 GB after 300 changes).
"""

from __future__ import annotations

import contextlib
import gc
import io
import sys
import threading
from pathlib import Path

import pytest

N_CHANGES = 300
WARM_UP = 60  # fills the bounded caches (64 frames of images and true depth, 4 predictions)
LIMIT_MB = 300.0


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise AssertionError("no VmRSS in /proc/self/status")


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/status")
def test_300_window_changes_keep_rss_within_300_mb():
    import viser

    from app.recording import RecordingBook, new_stream
    from app.rerun_sink import RerunSink
    from app.viser_panel import VizPanel
    from ffinit_core.camera import model_grid_for
    from ffinit_core.io.catalog import load_sequence
    from ffinit_core.session import InitializerSession

    rss_start = rss_mb()
    seq = load_sequence("room1")
    grid = model_grid_for(seq)
    book = RecordingBook()
    rec = new_stream(book.recording_id)
    mem = rec.memory_recording()
    sink = RerunSink(rec, sequence=seq, grid=grid, book=book)
    session = InitializerSession(seq, base={"K": 30})
    applied = threading.Event()
    with contextlib.redirect_stdout(io.StringIO()):
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    panel = VizPanel(
        server, session, sink=sink, book=book, overview=False, on_applied=lambda _o: applied.set()
    )
    n_windows = int(panel.h_window.max) + 1
    live_bytes = 0
    curve: list[tuple[int, float]] = []
    try:
        for k in range(WARM_UP + N_CHANGES):
            applied.clear()
            panel.h_window.value = (k + 1) % n_windows
            assert applied.wait(60) and panel.wait_idle(60)
            rec.flush()
            live_bytes += len(mem.drain_as_bytes())
            done = k + 1 - WARM_UP
            if done >= 0 and done % 25 == 0:
                gc.collect()
                curve.append((done, rss_mb()))
    finally:
        panel.close()
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()
    text = ", ".join(f"{n}: {mb:.0f}" for n, mb in curve)
    print(f"\nRSS MB at start {rss_start:.0f}; after n changes (post warm-up): {text}")
    print(f"live stream {live_bytes / (WARM_UP + N_CHANGES) / 1e6:.2f} MB per attempt")
    # every change ran as its own attempt, on its own window
    assert panel.history.count == WARM_UP + N_CHANGES == panel.worker.ran
    windows = [s.window_index for s in panel.history.summaries]
    assert windows[-1] == (WARM_UP + N_CHANGES) % n_windows
    # the panel keeps one attempt's stage records at most (none: its scene is drawn)
    assert panel.history.current.records == {}
    # the book keeps the heavy data (point clouds, images) of its newest attempts only
    assert book.heavy_units == min(book.keep_heavy, WARM_UP + N_CHANGES)
    growth = curve[-1][1] - curve[0][1]
    assert growth < LIMIT_MB, f"RSS grew {growth:.0f} MB over {N_CHANGES} changes ({text})"
