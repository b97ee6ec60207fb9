"""Benchmark of the tracking after an initialization: its cost, and old against new in one run.

Default: for each window an FF attempt runs (timed), then the VIO tracks ``--seconds`` from
it (timed, with the per-frame split KLT / factor construction / smoother update / online
propagation that ``TrackResult.timing_ms`` records on both clocks); the ratio track / attempt
is measured under the same load.

    python benchmarks/bench_track.py --seq room1 --windows 2 8 16 --seconds 10

``--against REV``: the tracker of REV (a temporary git worktree, bench_speed.old_tree) and
this tree's, each in its own worker process, asked in alternation (old, new, new, old, ...)
to track the sample from its true state (start_from_truth, the issue's covariance, each
tree's own defaults for the sequence's dataset) at every window for --seconds, --rounds
times. Each request tracks twice on one SensorData: ``alone`` (frames decoded, KLT fed)
and ``shared`` (the same start again: the KLT run is reused, as every further method of an
evaluation segment starting at that frame reuses it). Printed: median process CPU per
tracked second and the real-time factor (tracked s / CPU s) of each, and new / old.

    python benchmarks/bench_track.py --against 2c9bef5 --seq room1 --windows 5 12 19 --rounds 2

Last measured: docs/tracking.md.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SIGMA = (0.02, 0.01, 0.05, 0.005, 0.05)  # rot, pos, vel, b_g, b_a (issue 25)


def _clock() -> np.ndarray:
    return np.array([time.perf_counter(), time.process_time()])


# ------------------------------------------------------------------------- worker (one tree)
def _worker(seq_name: str) -> None:
    """Answer {"t_rel", "seconds"} lines with {"alone", "shared"} CPU seconds of run_vio."""
    editable = lambda f: "editable" in getattr(f, "__name__", type(f).__name__).lower()  # noqa: E731
    sys.meta_path[:] = [f for f in sys.meta_path if not editable(f)]  # only this tree's code
    from ffinit_core.session import open_session
    from ffinit_core.track.inputs import sensor_data
    from ffinit_core.track.start import start_from_truth
    from ffinit_core.track.vio import run_vio

    seq = open_session(seq_name).sequence
    try:
        from ffinit_core.options import InitConfig
    except ImportError:  # pragma: no cover - older trees
        from ffinit_core.init.config import InitConfig
    cfg = InitConfig.for_dataset(seq.dataset)
    cov = np.diag(np.repeat(SIGMA, 3) ** 2)
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        req = json.loads(line)
        t0 = int(seq.frames.t_ns[0])
        t_new = int(seq.frames.t_ns[seq.frames.nearest(t0 + int(req["t_rel"] * 1e9))])
        start = start_from_truth(seq, t_new, cov)
        data = sensor_data(seq, gravity=cfg.gravity)
        out = {}
        for key in ("alone", "shared"):  # the second run reuses the first one's KLT run
            tic = time.process_time()
            res = run_vio(data, start, t_new + int(req["seconds"] * 1e9), cfg)
            out[key] = time.process_time() - tic
        out["frames"] = int(res.tracked.sum())
        out["failure"] = None if res.failure is None else res.failure.reason
        print(json.dumps(out), flush=True)


def against(rev: str, seq: str, windows: list[float], seconds: float, rounds: int) -> int:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_speed import old_tree

    def start(tree: Path) -> subprocess.Popen:
        env = {**os.environ, "PYTHONPATH": str(tree)}
        cmd = [sys.executable, str(ROOT / "benchmarks" / "bench_track.py"), "--worker",
               "--seq", seq]  # fmt: skip
        p = subprocess.Popen(cmd, cwd=tree, env=env, stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)  # fmt: skip
        json.loads(p.stdout.readline())
        return p

    def ask(p: subprocess.Popen, t: float) -> dict:
        p.stdin.write(json.dumps({"t_rel": t, "seconds": seconds}) + "\n")
        p.stdin.flush()
        return json.loads(p.stdout.readline())

    print(f"load average at start: {os.getloadavg()}")
    res: dict[str, dict[str, list[float]]] = {w: {"alone": [], "shared": []}
                                              for w in ("old", "new")}  # fmt: skip
    with old_tree(rev, prefix="ffinit-bench-track-") as tree:
        workers = {"old": start(tree), "new": start(ROOT)}
        order = ["old", "new", "new", "old"]
        for r in range(rounds):
            for t in windows:
                for who in order if r % 2 == 0 else order[::-1]:
                    out = ask(workers[who], t)
                    for key in ("alone", "shared"):
                        res[who][key].append(out[key] / seconds)
                    print(f"  round {r} t = {t:g} s {who}: alone {out['alone']:.2f} s, shared "
                          f"{out['shared']:.2f} s CPU for {seconds:g} s ({out['frames']} frames,"
                          f" {out['failure'] or 'ok'})", flush=True)
        for p in workers.values():
            p.stdin.close()
            p.wait(timeout=60)
    print(f"\nmedian process CPU per tracked second (real-time factor = 1 / that), {rev} vs this"
          " tree:")  # fmt: skip
    for key in ("alone", "shared"):
        old, new = statistics.median(res["old"][key]), statistics.median(res["new"][key])
        print(f"  {key:6s}: old {old:.3f} ({1 / old:.2f}x real time), new {new:.3f} "
              f"({1 / new:.2f}x real time), new / old {new / old:.2f}")
    print(f"load average at end: {os.getloadavg()}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seq", default="room1")
    ap.add_argument("--model", default="vggt", help="emulator profile or model (vggt)")
    ap.add_argument("--method", default="ff")
    ap.add_argument("--windows", type=float, nargs="+", default=[2.0, 8.0, 16.0],
                    help="t_new of each init window, s from the first frame")  # fmt: skip
    ap.add_argument("--seconds", type=float, default=10.0, help="tracked time per window")
    ap.add_argument("--against", help="git revision of the old tracker (one run, alternating)")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        _worker(args.seq)
        return 0
    if args.against:
        return against(args.against, args.seq, args.windows, args.seconds, args.rounds)

    from ffinit_core.session import open_session
    from ffinit_core.track.evaluate import track_result
    from ffinit_core.track.inputs import sensor_data
    from ffinit_core.types import NS_PER_S

    session = open_session(args.seq)
    seq = session.sequence
    cfg = session.config({"method": args.method, "model": args.model})
    data = sensor_data(seq, gravity=cfg.gravity)
    t0 = int(seq.frames.t_ns[0])
    rows = []
    parts = ("klt", "factors", "update", "propagate")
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
        split = {k: float(np.sum(res.timing_ms.get(f"{k}_cpu", 0.0))) / 1e3 for k in parts}
        rows.append((init, track, frames, split))
        print(
            f"t = {t:5.1f} s: init {init[0]:6.2f} s wall / {init[1]:5.2f} s CPU | track "
            f"{frames} frames {track[0]:6.2f} s wall / {track[1]:5.2f} s CPU ("
            + ", ".join(f"{k} {split[k]:.2f}" for k in parts)
            + f" s CPU; per keyframe update "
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
    for part in parts:
        print(f"  {part:9s} {statistics.median(r[3][part] for r in rows):5.2f} s CPU per window")
    print(f"load average at end: {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
