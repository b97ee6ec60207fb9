"""The cost of an explanation in attempts, in one run: explain_attempt / one attempt, for
one worker (the serial path) and for the cores (the substitutions in worker processes).

    python benchmarks/bench_explain.py [--seq room1] [--windows 6] [--method ff] [--model vggt]
                                       [--jobs 1 --jobs 2]

On evenly spaced windows, each measured cold in this process (a new session: its model
built, no prediction memoized; the sequence and its decoded images are shared, as in the
panel): one attempt, and the explanation of the same window (its original attempt
included) with each worker count, in an order rotated from window to window so the drift of
a loaded machine falls on all. The parallel explanations use the process's one pool
(session_pool.shared_pool), started before the first window (its start-up is printed apart:
the panel and a long session pay it once); its workers keep their sessions across windows,
as they do in the panel. Prints the medians, the ratio of the medians, the median of the
per-window ratios and the speed-up of each worker count over the serial path. Target
(issue 19): at most 12 attempts.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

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


#: jobs -> CPU seconds of each explanation: this process's, plus its pool workers' (read from
#: /proc); the serial path's CPU / wall is the cores it already keeps busy (the emulator and
#: the image decoding run on threads)
CPU: dict[int, list[float]] = {}
CORES_USED: list[float] = []
_POOL_PIDS: list[int] = []  # the shared pool's workers (start_pool)


def workers_cpu_s(jobs: int) -> float | None:
    """CPU seconds (user + system) the shared pool's workers have used; None without /proc
    or when a worker was restarted (its pid is gone)."""
    if jobs == 1:
        return 0.0
    try:
        total = 0
        for pid in _POOL_PIDS:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            total += int(fields[11]) + int(fields[12])
        return total / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def time_explanation(seq, base: dict, t: int, jobs: int) -> tuple[float, int, str]:
    """One cold explanation with ``jobs`` workers: (seconds, attempts with the original,
    cause)."""
    session = InitializerSession(seq, base=base)
    w0 = workers_cpu_s(jobs)
    c0, t0 = time.process_time(), time.perf_counter()
    e = explain_attempt(session, t, jobs=jobs)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    w1 = workers_cpu_s(jobs)
    if jobs == 1:
        CORES_USED.append(cpu / wall)
    if w0 is not None and w1 is not None:
        CPU.setdefault(jobs, []).append(cpu + w1 - w0)
    return wall, len(e.trials) + 1, e.cause


def start_pool(seq, jobs: int) -> float:
    """Start the shared pool for this sequence (workers built, their sessions made) and
    return the seconds it took."""
    t0 = time.perf_counter()
    pool = shared_pool(SessionSpec(seq), jobs)
    pool.run(_ready, [None] * jobs)
    _POOL_PIDS[:] = pool.pids()
    return time.perf_counter() - t0


def _ready(session, _task) -> bool:
    return session is not None


def bench(name: str, args, jobs_list: list[int]) -> None:
    base = {"method": args.method, "model": args.model}
    seq = load_sequence(name)
    times = InitializerSession(seq, base=base).attempt_times()
    pick = np.linspace(len(times) * 0.1, len(times) - 1, args.windows).round().astype(int)
    for jobs in jobs_list:
        if jobs > 1:
            print(f"  {name}: pool of {jobs} workers started in {start_pool(seq, jobs):.2f} s")
    runs = ["attempt"] + [f"jobs={j}" for j in jobs_list]
    secs: dict[str, list[float]] = {r: [] for r in runs}
    trials, causes = [], []
    for k, i in enumerate(pick):
        t = int(times[i])
        order = runs[k % len(runs) :] + runs[: k % len(runs)]
        got = {}
        for r in order:
            if r == "attempt":
                got[r] = time_attempt(seq, base, t)
            else:
                got[r], n, cause = time_explanation(seq, base, t, int(r.split("=")[1]))
        for r in runs:
            secs[r].append(got[r])
        trials.append(n)
        causes.append(cause)
        parts = "  ".join(f"{r} {1e3 * got[r]:7.0f} ms ({got[r] / got['attempt']:5.2f})"
                          for r in runs[1:])  # fmt: skip
        print(f"  {name} window {i}: attempt {1e3 * got['attempt']:6.0f} ms  {parts}  "
              f"({n} attempts, {cause})", flush=True)  # fmt: skip
    m1 = statistics.median(secs["attempt"])
    if CORES_USED:
        print(f"  jobs=1 kept {statistics.median(CORES_USED):.2f} cores busy (median CPU / wall)")
        CORES_USED.clear()
    if CPU:
        cpu = {j: statistics.median(v) for j, v in CPU.items()}
        c1 = cpu.get(1)
        print("  CPU seconds per explanation (median, this process + its workers): " + ", ".join(
            f"jobs={j} {c:.2f}" + (f" ({c / c1:.2f}x)" if c1 and j != 1 else "")
            for j, c in sorted(cpu.items())))  # fmt: skip
        CPU.clear()
    n_med = statistics.median(trials)
    print(f"{name} ({args.method}, {args.model}), {len(pick)} windows, median attempt "
          f"{1e3 * m1:.0f} ms, attempts per explanation median {n_med:g}:")  # fmt: skip
    serial = secs.get("jobs=1")
    for r in runs[1:]:
        m = statistics.median(secs[r])
        per = statistics.median(b / a for a, b in zip(secs["attempt"], secs[r], strict=True))
        speed = ""
        if serial is not None and r != "jobs=1":
            up = statistics.median(s / p for s, p in zip(serial, secs[r], strict=True))
            speed = f"; speed-up over jobs=1 (median per window) {up:.2f}x"
        print(f"  {r}: median explanation {1e3 * m:.0f} ms; ratio of medians {m / m1:.2f}, "
              f"median ratio {per:.2f} (target <= {TARGET:g}){speed}")  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seq", action="append", default=None)
    p.add_argument("--windows", type=int, default=6)
    p.add_argument("--method", default="ff")
    p.add_argument("--model", default="vggt")
    p.add_argument("--jobs", type=int, action="append", default=None,
                   help="worker counts to compare (default: 1 and the cores)")  # fmt: skip
    args = p.parse_args()
    jobs_list = args.jobs or sorted({1, default_jobs()})
    print(f"cores {default_jobs()} (sched_getaffinity), load average "
          f"{' '.join(f'{x:.1f}' for x in os.getloadavg())}", flush=True)  # fmt: skip
    try:
        for name in args.seq or ["room1"]:
            bench(name, args, jobs_list)
    finally:
        close_shared_pool()
    print(f"load average at the end {' '.join(f'{x:.1f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
