"""FF refinement + covariance with one OpenBLAS thread vs OpenBLAS's default, in one run.

    python benchmarks/bench_blas_threads.py [--seq room1] [--windows 15] [--rounds 5]
           [--pairs 3] [--clock wall|cpu]

Starts pairs of ``bench_speed.py`` workers on this tree, one with OPENBLAS_NUM_THREADS=1 and
one without it (OpenBLAS then uses one thread per core), asks both for the same FF attempts
in alternation and prints, per pair, the median over windows x rounds of refine +
covariance and of the attempt without the prediction, and the ratio one thread / default.
A fresh pair per --pairs: the load of a shared machine drifts between them.
"""

from __future__ import annotations

import argparse
import statistics
import sys

from bench_speed import ROOT, Worker, derived_timings

KEYS = ("refine + covariance", "attempt - prediction")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seq", default="room1")
    ap.add_argument("--model", default="vggt")
    ap.add_argument("--windows", type=int, default=15)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall")
    args = ap.parse_args()
    print(f"{args.seq}, model {args.model}, FF, prediction cached: {args.windows} windows x "
          f"{args.rounds} rounds per pair, medians in ms ({args.clock} clock)")  # fmt: skip
    print(f"  {'pair':<6}{'key':<24}{'1 thread':>10}{'default':>10}{'1 / def':>9}")
    for pair in range(args.pairs):
        setup = (ROOT, args.seq, args.model, args.clock, "cached")
        workers = {"1 thread": Worker(*setup, env={"OPENBLAS_NUM_THREADS": "1"}),
                   "default": Worker(*setup, env={"OPENBLAS_NUM_THREADS": None})}  # fmt: skip
        t_all = workers["default"].t_ns
        step = max(1, (len(t_all) - 20) // args.windows)
        times = t_all[20::step][: args.windows]
        got = {name: {k: [] for k in KEYS} for name in workers}
        for r in range(args.rounds):
            for k, t in enumerate(times):
                names = list(workers) if (r + k + pair) % 2 == 0 else list(workers)[::-1]
                for name in names:
                    out = workers[name].ask(method="ff", t_ns=int(t), warm=r == 0)
                    for key, v in derived_timings(out["timing_ms"]).items():
                        if key in got[name] and out["success"] is not None:
                            got[name][key].append(v)
        for w in workers.values():
            w.close()
        for key in KEYS:
            a = statistics.median(got["1 thread"][key])
            b = statistics.median(got["default"][key])
            print(f"  {pair + 1:<6}{key:<24}{a:>10.2f}{b:>10.2f}{a / b:>9.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
