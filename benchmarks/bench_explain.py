"""The cost of an explanation in attempts, in one run: explain_attempt / one attempt.

    python benchmarks/bench_explain.py [--seq room1] [--windows 6] [--method ff] [--model vggt]

On evenly spaced windows, each measured cold (a new session: its model built, no prediction
memoized; the sequence and its decoded images are shared, as in the panel): one attempt, and
the explanation of the same window (its original attempt included), in alternating order so
the drift of a loaded machine falls on both. Prints the medians, the ratio of the medians and
the median of the per-window ratios. Target (issue 19): at most 12.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ffinit_core.explain import explain_attempt  # noqa: E402
from ffinit_core.session import InitializerSession, load_sequence  # noqa: E402

TARGET = 12.0


def time_attempt(seq, base: dict, t: int) -> float:
    """One cold attempt (new session) in seconds."""
    session = InitializerSession(seq, base=base)
    t0 = time.perf_counter()
    session.attempt(t)
    return time.perf_counter() - t0


def time_explanation(seq, base: dict, t: int) -> tuple[float, int, str]:
    """One cold explanation: (seconds, attempts run with the original, cause)."""
    session = InitializerSession(seq, base=base)
    t0 = time.perf_counter()
    e = explain_attempt(session, t)
    return time.perf_counter() - t0, len(e.trials) + 1, e.cause


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seq", action="append", default=None)
    p.add_argument("--windows", type=int, default=6)
    p.add_argument("--method", default="ff")
    p.add_argument("--model", default="vggt")
    args = p.parse_args()
    base = {"method": args.method, "model": args.model}
    for name in args.seq or ["room1"]:
        seq = load_sequence(name)
        times = InitializerSession(seq, base=base).attempt_times()
        pick = np.linspace(len(times) * 0.1, len(times) - 1, args.windows).round().astype(int)
        one, expl, ratios, trials = [], [], [], []
        for k, i in enumerate(pick):
            t = int(times[i])
            if k % 2 == 0:
                a = time_attempt(seq, base, t)
                b, n, cause = time_explanation(seq, base, t)
            else:
                b, n, cause = time_explanation(seq, base, t)
                a = time_attempt(seq, base, t)
            one.append(a)
            expl.append(b)
            ratios.append(b / a)
            trials.append(n)
            print(f"  {name} window {i}: attempt {1e3 * a:7.1f} ms  explanation "
                  f"{1e3 * b:8.1f} ms  ratio {b / a:5.2f}  ({n} attempts, {cause})",
                  flush=True)  # fmt: skip
        m1, m2 = statistics.median(one), statistics.median(expl)
        print(f"{name} ({args.method}, {args.model}), {len(pick)} windows: median attempt "
              f"{1e3 * m1:.1f} ms, median explanation {1e3 * m2:.1f} ms; ratio of medians "
              f"{m2 / m1:.2f}, median ratio {statistics.median(ratios):.2f} "
              f"(target <= {TARGET:g}); attempts per explanation median "
              f"{statistics.median(trials):g}")  # fmt: skip


if __name__ == "__main__":
    main()
