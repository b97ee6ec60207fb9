"""Benchmark of the tracking after an initialization, against one initialization attempt.

For each window an FF attempt runs (timed), then the VIO tracks ``--seconds`` from it
(timed, with the per-frame split KLT / factor construction / smoother update that
``TrackResult.timing_ms`` records on both clocks). Everything runs in one process, one after
the other, so the ratio track / attempt is measured under the same load. Prints wall and
process CPU medians per segment, the split, and the load average (2-core machine shared with
other jobs: wall times move with the load, CPU time much less).

    python benchmarks/bench_track.py --seq room1 --windows 2 8 16 --seconds 10

Last measured (docs/tracking.md).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from ffinit_core.session import open_session
from ffinit_core.track.evaluate import track_result
from ffinit_core.track.inputs import sensor_data
from ffinit_core.types import NS_PER_S


def _clock() -> np.ndarray:
    return np.array([time.perf_counter(), time.process_time()])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seq", default="room1")
    ap.add_argument("--model", default="vggt", help="emulator profile or model (vggt)")
    ap.add_argument("--method", default="ff")
    ap.add_argument("--windows", type=float, nargs="+", default=[2.0, 8.0, 16.0],
                    help="t_new of each init window, s from the first frame")  # fmt: skip
    ap.add_argument("--seconds", type=float, default=10.0, help="tracked time per window")
    args = ap.parse_args(argv)

    session = open_session(args.seq)
    seq = session.sequence
    cfg = session.config({"method": args.method, "model": args.model})
    data = sensor_data(seq, gravity=cfg.gravity)
    t0 = int(seq.frames.t_ns[0])
    rows = []
    print(f"load average at start: {os.getloadavg()}")
    for t in args.windows:
        t_new = int(session.t_new_at(seq.frames.nearest(t0 + int(t * NS_PER_S))))
        tic = _clock()
        result = session.attempt(t_new, cfg)
        init = _clock() - tic
        if result.failure is not None:
            print(f"t = {t:g} s: init failed ({result.failure.reason}), skipped")
            continue
        tic = _clock()
        out = track_result(seq, result, cfg, t_new + int(args.seconds * NS_PER_S), data)
        track = _clock() - tic
        res = out.result
        frames = int(res.tracked.sum())
        kf = res.is_keyframe
        split = {k: float(np.sum(res.timing_ms[f"{k}_cpu"])) / 1e3 for k in ("klt", "factors",
                                                                             "update")}  # fmt: skip
        rows.append((init, track, frames, split))
        print(
            f"t = {t:5.1f} s: init {init[0]:6.2f} s wall / {init[1]:5.2f} s CPU | track "
            f"{frames} frames {track[0]:6.2f} s wall / {track[1]:5.2f} s CPU "
            f"(KLT {split['klt']:.2f}, factors {split['factors']:.2f}, update "
            f"{split['update']:.2f} s CPU; per keyframe update "
            f"{np.median(res.timing_ms['update_cpu'][kf][1:]):.1f} ms) | Traj. ATE "
            f"{out.traj_ate_m:.3f} m, {out.failure.reason if out.failure else 'ok'}"
        )
    if not rows:
        return 1
    med = lambda i, k: statistics.median(r[i][k] for r in rows)  # noqa: E731
    print(f"\nmedian over {len(rows)} windows ({args.seconds:g} s tracked each):")
    for k, clock in ((0, "wall"), (1, "CPU")):
        print(f"  {clock:4s}: init attempt {med(0, k):6.2f} s, track {med(1, k):6.2f} s, "
              f"ratio track / attempt {statistics.median(r[1][k] / r[0][k] for r in rows):5.1f}, "
              f"track / real time {med(1, k) / args.seconds:4.2f}")  # fmt: skip
    for part in ("klt", "factors", "update"):
        print(f"  {part:8s} {statistics.median(r[3][part] for r in rows):5.2f} s CPU per window")
    print(f"load average at end: {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
