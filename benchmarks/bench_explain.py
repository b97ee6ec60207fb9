"""The cost of an explanation in attempts, in one run: explain_attempt / one attempt, on one
core's path (jobs = 1) and with the substitutions in worker processes (jobs = the cores).

    python benchmarks/bench_explain.py [--seq room1] [--windows 6] [--method ff] [--model vggt]
                                       [--jobs 2]

On evenly spaced windows, in an order rotated from window to window (so the drift of a
loaded machine falls on all), each window is measured as:

- ``attempt``: one cold attempt (a new session: its model built, nothing memoized; the
  sequence and its decoded images are shared, as in the panel), the unit of the ratios;
- ``serial cold``: the explanation (its original attempt included) on a new session, jobs=1;
- ``serial kept``: the explanation, jobs=1, on one session kept across the windows (its
  models built once, as the panel's session is);
- ``jobs=N``: the explanation on the process's one pool of N workers
  (session_pool.shared_pool), started before the first window (its start-up is printed
  apart: the panel and a long session pay it once); its workers keep their sessions across
  windows, as they do in the panel.

Prints per mode the median explanation, the ratio of the medians, the median per-window
ratio, the CPU seconds (this process and its workers, from /proc) and the cores the serial
path keeps busy (CPU / wall), and the parallel speed-up over ``serial kept`` (the fair
comparison: both keep their sessions). Target (issue 19): at most 12 attempts.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ffinit_core.explain import explain_attempt  # noqa: E402
from ffinit_core.session import InitializerSession, load_sequence  # noqa: E402
from ffinit_core.session_pool import (  # noqa: E402
    SessionSpec,
    close_shared_pool,
    default_jobs,
    shared_pool,
)

TARGET = 12.0


def time_attempt(seq, base: dict, t: int) -> float:
    """One cold attempt (new session) in seconds."""
    session = InitializerSession(seq, base=base)
    t0 = time.perf_counter()
    session.attempt(t)
    return time.perf_counter() - t0


def workers_cpu_s(pids: list[int]) -> float | None:
    """CPU seconds (user + system) these processes have used; None without /proc or when
    one is gone (a restarted worker)."""
    try:
        total = 0
        for pid in pids:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            total += int(fields[11]) + int(fields[12])
        return total / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def time_explanation(session, t: int, jobs: int, pids: list[int]) -> tuple[float, float, Any]:
    """One explanation: (wall seconds, CPU seconds of this process and the workers, it)."""
    w0 = workers_cpu_s(pids)
    c0, t0 = time.process_time(), time.perf_counter()
    e = explain_attempt(session, t, jobs=jobs)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    w1 = workers_cpu_s(pids)
    return wall, (cpu + w1 - w0) if w0 is not None and w1 is not None else float("nan"), e


def _ready(session, _task) -> bool:
    return session is not None


def bench(name: str, args, jobs: int) -> None:
    base = {"method": args.method, "model": args.model}
    seq = load_sequence(name)
    kept = InitializerSession(seq, base=base)
    times = kept.attempt_times()
    pick = np.linspace(len(times) * 0.1, len(times) - 1, args.windows).round().astype(int)
    t0 = time.perf_counter()
    pool = shared_pool(SessionSpec(seq), jobs)
    pool.run(_ready, [None] * jobs)
    pids = pool.pids()
    print(f"  {name}: pool of {jobs} workers started in {time.perf_counter() - t0:.2f} s")
    par = f"jobs={jobs}"
    runs = ["attempt", "serial cold", "serial kept", par]
    wall: dict[str, list[float]] = {r: [] for r in runs}
    cpu: dict[str, list[float]] = {r: [] for r in runs[1:]}
    trials = []
    for k, i in enumerate(pick):
        t = int(times[i])
        got: dict[str, float] = {}
        for r in runs[k % len(runs) :] + runs[: k % len(runs)]:
            if r == "attempt":
                got[r] = time_attempt(seq, base, t)
                continue
            if r == "serial cold":
                w, c, e = time_explanation(InitializerSession(seq, base=base), t, 1, [])
            elif r == "serial kept":
                w, c, e = time_explanation(kept, t, 1, [])
            else:
                w, c, e = time_explanation(InitializerSession(seq, base=base), t, jobs, pids)
            got[r] = w
            cpu[r].append(c)
        for r in runs:
            wall[r].append(got[r])
        trials.append(len(e.trials) + 1)
        parts = "  ".join(f"{r} {1e3 * got[r]:6.0f} ms ({got[r] / got['attempt']:5.2f})"
                          for r in runs[1:])  # fmt: skip
        print(f"  {name} window {i}: attempt {1e3 * got['attempt']:5.0f} ms  {parts}  "
              f"({len(e.trials) + 1} attempts, {e.cause})", flush=True)  # fmt: skip
    m1 = statistics.median(wall["attempt"])
    n = statistics.median(trials)
    print(f"{name} ({args.method}, {args.model}), {len(pick)} windows, median attempt "
          f"{1e3 * m1:.0f} ms, attempts per explanation median {n:g}:")  # fmt: skip
    for r in runs[1:]:
        m = statistics.median(wall[r])
        per = statistics.median(b / a for a, b in zip(wall["attempt"], wall[r], strict=True))
        busy = ""
        if r != par:
            cores = statistics.median(c / w for c, w in zip(cpu[r], wall[r], strict=True))
            busy = f"; {cores:.2f} cores busy"
        print(f"  {r:12s} median {1e3 * m:6.0f} ms; ratio of medians {m / m1:5.2f}, median "
              f"ratio {per:5.2f} (target <= {TARGET:g}); CPU {statistics.median(cpu[r]):.2f} s"
              f"{busy}")  # fmt: skip
    up = statistics.median(s / p for s, p in zip(wall["serial kept"], wall[par], strict=True))
    print(f"  {par} over serial kept: median per-window speed-up {up:.2f}x")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seq", action="append", default=None)
    p.add_argument("--windows", type=int, default=6)
    p.add_argument("--method", default="ff")
    p.add_argument("--model", default="vggt")
    p.add_argument("--jobs", type=int, default=None, help="workers (default: the cores)")
    args = p.parse_args()
    jobs = args.jobs or max(default_jobs(), 2)
    print(f"cores {default_jobs()} (sched_getaffinity), load average "
          f"{' '.join(f'{x:.1f}' for x in os.getloadavg())}", flush=True)  # fmt: skip
    try:
        for name in args.seq or ["room1"]:
            bench(name, args, jobs)
    finally:
        close_shared_pool()
    print(f"load average at the end {' '.join(f'{x:.1f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
