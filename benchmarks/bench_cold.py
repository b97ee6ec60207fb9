"""Cold start: the first FF attempt of a fresh process, with an empty and with a filled
numba cache, and the console script's whole run the same two ways.

    python benchmarks/bench_cold.py [--seq room1] [--t 12.5] [--method ff] [--rounds 2]

Every case runs in a new Python process with its own NUMBA_CACHE_DIR (a temporary folder:
the user's cache is not touched): ``empty`` starts from an empty folder (numba compiles
every kernel the attempt calls, and writes them), ``filled`` from the folder the empty run
left (numba loads them). A process reports, wall clock and process CPU time: importing the
pipeline, the first attempt, a second attempt of the same window (the steady state), and
how many kernels numba compiled and loaded from its cache. Then ``ffinit-run --json`` (the
console script, ``python -m app.cli_run``) on the same window, whole process, wall clock.
Each round uses new folders; the medians over rounds are printed. The window's render must
exist (or the first process renders it).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_CHILD = r"""
import json, sys, time
w0, c0 = time.perf_counter(), time.process_time()
import app  # noqa: F401 - as the console scripts: OpenBLAS threads before numpy
from ffinit_core.options import InitConfig
from ffinit_core.pipeline import initialize
from ffinit_core.session import load_sequence
w1, c1 = time.perf_counter(), time.process_time()
seq = load_sequence(sys.argv[1])
cfg = InitConfig.for_dataset(seq.dataset, method=sys.argv[3], model="vggt")
t_ns = seq.t0_ns + int(float(sys.argv[2]) * 1e9)
w2, c2 = time.perf_counter(), time.process_time()
first = initialize(seq, t_ns, cfg)
w3, c3 = time.perf_counter(), time.process_time()
second = initialize(seq, t_ns, cfg)
w4, c4 = time.perf_counter(), time.process_time()
import numba
from ffinit_core import jit
hits = misses = 0
for name in jit.kernel_modules():
    mod = sys.modules.get(name)
    for fn in vars(mod).values() if mod else ():
        if isinstance(fn, numba.core.registry.CPUDispatcher):
            hits += sum(fn.stats.cache_hits.values())
            misses += sum(fn.stats.cache_misses.values())
print(json.dumps({"import_s": [w1 - w0, c1 - c0], "first_s": [w3 - w2, c3 - c2],
                  "second_ms": [1e3 * (w4 - w3), 1e3 * (c4 - c3)],
                  "success": [bool(first.success), bool(second.success)],
                  "compiled": misses, "loaded": hits}))
"""


def _env(cache: Path) -> dict[str, str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "NUMBA_CACHE_DIR": str(cache)}
    return env


def attempt_process(cache: Path, seq: str, t_s: float, method: str) -> dict:
    out = subprocess.run([sys.executable, "-c", _CHILD, seq, str(t_s), method], cwd=ROOT,
                         env=_env(cache), check=True, capture_output=True, text=True)  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def cli_process(cache: Path, seq: str, t_s: float, method: str) -> float:
    """Wall seconds of one ``ffinit-run --json`` process."""
    cmd = [sys.executable, "-m", "app.cli_run", "--seq", seq, "--t", str(t_s), "--method",
           method, "--model", "vggt", "--json"]  # fmt: skip
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=ROOT, env=_env(cache), check=True, capture_output=True, text=True)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seq", default="room1")
    ap.add_argument("--t", type=float, default=12.5, help="window end, s after the start")
    ap.add_argument("--method", default="ff")
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args(argv)
    rows: dict[str, list[dict]] = {"empty": [], "filled": []}
    cli: dict[str, list[float]] = {"empty": [], "filled": []}
    with tempfile.TemporaryDirectory(prefix="ffinit-bench-cold-") as tmp:
        for r in range(args.rounds):
            for tag, run, out in (("attempt", attempt_process, rows),
                                  ("cli", cli_process, cli)):  # fmt: skip
                cache = Path(tmp) / f"{tag}-{r}"  # empty, then filled by the first process
                for kind in ("empty", "filled"):
                    out[kind].append(run(cache, args.seq, args.t, args.method))
    print(f"{args.seq}, t = {args.t} s, method {args.method}, model vggt: medians of "
          f"{args.rounds} fresh processes per case (wall / CPU)")  # fmt: skip
    print(
        f"  {'numba cache':<12}{'import s':>16}{'first attempt s':>20}"
        f"{'second attempt ms':>22}{'compiled':>10}{'loaded':>8}{'ffinit-run s':>14}"
    )
    for kind, got in rows.items():

        def med(key: str, i: int, got: list = got) -> float:
            return statistics.median(g[key][i] for g in got)

        comp = statistics.median(g["compiled"] for g in got)
        load = statistics.median(g["loaded"] for g in got)
        print(f"  {kind:<12}{med('import_s', 0):>8.2f} /{med('import_s', 1):>6.2f}"
              f"{med('first_s', 0):>11.2f} /{med('first_s', 1):>6.2f}"
              f"{med('second_ms', 0):>13.1f} /{med('second_ms', 1):>6.1f}"
              f"{comp:>10.0f}{load:>8.0f}{statistics.median(cli[kind]):>14.2f}")  # fmt: skip
    ok = all(all(g["success"]) for got in rows.values() for g in got)
    print(f"  every attempt succeeded: {ok}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
