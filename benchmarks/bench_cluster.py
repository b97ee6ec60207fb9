"""Ray's overhead on one machine: the room1 protocol on a local Ray vs the local process pool.

    python benchmarks/bench_cluster.py               # room1, ff,sc,dongsi, 5 rounds
    python benchmarks/bench_cluster.py --rounds 3 --methods ff --seq room1

Each round runs, each in a fresh process, ``run_protocol`` as ``ffinit-eval --engine local
--jobs 2`` does and as ``ffinit-eval --engine ray --jobs 2`` does (a local Ray instance with 2
CPUs: 2 workers), in alternating order (the machine is shared: load drifts). Timed: the
protocol itself (for both: worker processes, their imports, opening room1, every attempt) and,
for Ray, its start-up (``ray.init``) and shut-down separately. The driver's own imports and the
sequence check are the same for both and not timed. Prints every round, the medians and the
ratios ray / local (issue #17's target: <= 1.3 for the protocol).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

RUN = """
import json, sys, time
from ffinit_core.eval.engine import LocalEngine, RayEngine
from ffinit_core.eval.runner import run_protocol
from ffinit_core.eval.source import PipelineSource

engine_name, seq, methods, out = sys.argv[1], sys.argv[2], sys.argv[3].split(","), sys.argv[4]
src = PipelineSource(model="vggt")
label = src.register(seq)
src.sequence(label)  # what ffinit-eval checks before any work (not timed)
res = {}
if engine_name == "ray":
    t0 = time.perf_counter()
    engine = RayEngine(jobs=2)
    engine.connect()
    res["startup_s"] = time.perf_counter() - t0
    res["where"] = engine.describe()
else:
    engine = LocalEngine(2)
t0 = time.perf_counter()
run = run_protocol(out, [label], methods, src, engine=engine, progress=False)
res["run_s"] = time.perf_counter() - t0
res["attempts"] = len(run.attempts)
t0 = time.perf_counter()
engine.__exit__(None, None, None)
res["shutdown_s"] = time.perf_counter() - t0
print(json.dumps(res))
"""


def one_run(engine: str, seq: str, methods: str) -> dict:
    with tempfile.TemporaryDirectory() as d:
        proc = subprocess.run(
            [sys.executable, "-c", RUN, engine, seq, methods, str(Path(d) / "out")],
            capture_output=True, text=True, cwd=ROOT, check=False,
        )  # fmt: skip
    if proc.returncode != 0:
        raise SystemExit(f"{engine} run failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seq", default="room1")
    ap.add_argument("--methods", default="ff,sc,dongsi")
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    local, ray = [], []
    for i in range(args.rounds):
        order = ("local", "ray") if i % 2 == 0 else ("ray", "local")
        for engine in order:
            res = one_run(engine, args.seq, args.methods)
            (local if engine == "local" else ray).append(res)
            extra = (f", start-up {res['startup_s']:.2f} s, shut-down {res['shutdown_s']:.2f} s"
                     f" ({res['where']})" if engine == "ray" else "")  # fmt: skip
            print(f"round {i + 1} {engine:5s}: protocol {res['run_s']:.2f} s "
                  f"({res['attempts']} attempts){extra}", flush=True)  # fmt: skip
    med = statistics.median
    l_run = med(r["run_s"] for r in local)
    r_run = med(r["run_s"] for r in ray)
    r_start = med(r["startup_s"] for r in ray)
    r_total = med(r["startup_s"] + r["run_s"] for r in ray)
    print(f"\n{args.seq}, {args.methods}, medians of {args.rounds} rounds:")
    print(f"  --engine local --jobs 2: protocol {l_run:.2f} s")
    print(f"  --engine ray (2 workers): protocol {r_run:.2f} s; local cluster start-up "
          f"{r_start:.2f} s, shut-down {med(r['shutdown_s'] for r in ray):.2f} s")  # fmt: skip
    print(f"  ratio ray / local, protocol: {r_run / l_run:.2f} (target <= 1.3)")
    print(f"  ratio ray / local, with the cluster's start-up: {r_total / l_run:.2f}")


if __name__ == "__main__":
    main()
