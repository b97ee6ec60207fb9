"""Benchmark every method's stages on the same windows, and the whole protocol on room1.

    python benchmarks/bench_all.py                 # room1 sample, 20 windows, vggt emulator
    python benchmarks/bench_all.py --windows 40 --seq room1 --model vggt --skip-protocol

Prints medians per stage and method (from InitResult.timing_ms), the ratio FF / Dong-Si and
SC / Dong-Si of the whole attempt, vectorized / loop RANSAC on the same linear systems, and
the wall time of ``ffinit-eval --seq room1 --methods ff,sc,dongsi,lc,dep_ab,dep_const`` (jobs 1
and 2). Medians
and ratios only: speed is measured here, never asserted in tests.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import statistics
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

METHODS = ("ff", "sc", "dongsi", "lc", "dep_ab", "dep_const")  # every registered method


class Capture:
    """Observer keeping the records of the last attempt (for re-timing single stages)."""

    def __init__(self) -> None:
        self.records: dict[str, Any] = {}

    def on_stage(self, stage: str, record: Any) -> None:
        self.records[stage] = record


def _median(values: list[float]) -> float:
    return statistics.median(values) if values else float("nan")


def window_times(seq: Any, n: int, window_s: float, step_s: float) -> list[int]:
    """n attempt times, step_s apart, starting at the first frame + L + 1 s."""
    t = np.asarray(seq.frames.t_ns, dtype=np.int64)
    out = []
    target = t[0] + int((window_s + 1.0) * 1e9)
    while len(out) < n and target <= t[-1]:
        out.append(int(t[np.searchsorted(t, target)]))
        target += int(step_s * 1e9)
    return out


def bench_stages(seq: Any, times: list[int], model_name: str, cache: str | None) -> dict:
    """Per method: stage -> list of ms, plus the captured linear systems of ff."""
    from ffinit_core import pipeline
    from ffinit_core.models.factory import make_model
    from ffinit_core.options import InitConfig

    stages: dict[str, dict[str, list[float]]] = {m: defaultdict(list) for m in METHODS}
    success: dict[str, int] = defaultdict(int)
    systems = []
    for method in METHODS:
        cfg = InitConfig.for_dataset(seq.dataset, method=method, model=model_name)
        model = make_model(cfg.model, seq, cfg.seed, cache)
        pipeline.initialize(seq, times[0], cfg, model=model)  # warm-up (imports, caches)
        seq.frames._images.clear()  # the first pass decodes every keyframe image
        for t in times:
            cap = Capture()
            res = pipeline.initialize(seq, t, cfg, model=model, observers=(cap,))
            success[method] += int(res.success)
            timing = res.timing_ms or {}
            for k, v in timing.items():
                stages[method][k].append(float(v))
            stages[method]["attempt - prediction"].append(_without_model(timing))
            if method == "ff" and "linear_system" in cap.records and "samples" in cap.records:
                systems.append((cap.records["linear_system"], cap.records["samples"], cfg))
        for t in times:  # again: the images are decoded now (the debugger's slider, a sweep)
            res = pipeline.initialize(seq, t, cfg, model=model)
            stages[method]["attempt - prediction, warm"].append(_without_model(res.timing_ms))
        # The second pass above re-decodes when a pass needs more images than the cache
        # holds (20 windows: ~80 keyframes > 64). Here each window runs right after itself,
        # so its images are certainly cached: the attempt without decoding.
        for t in times:
            pipeline.initialize(seq, t, cfg, model=model)
            res = pipeline.initialize(seq, t, cfg, model=model)
            stages[method]["attempt - prediction, cached"].append(_without_model(res.timing_ms))
    return {"stages": stages, "success": success, "systems": systems}


def _without_model(timing: dict | None) -> float:
    """The attempt's time without the model's prediction (DESIGN §10's "whole attempt")."""
    timing = timing or {}
    return float(timing.get("total", np.nan)) - float(timing.get("prediction", 0.0))


def bench_ransac(systems: list, repeats: int = 3) -> tuple[float, float] | None:
    """Median ms of vectorized and loop RANSAC on the same systems (None if no loop)."""
    from ffinit_core.init import ransac

    loop = getattr(ransac, "run_ransac_loop", None)
    if loop is None or not systems:
        return None
    vec_ms, loop_ms = [], []
    for system, samples, cfg in systems:
        for fn, acc in ((ransac.run_ransac, vec_ms), (loop, loop_ms)):
            best = float("inf")
            for _ in range(repeats):
                t0 = time.perf_counter()
                fn(system, samples, cfg)
                best = min(best, (time.perf_counter() - t0) * 1e3)
            acc.append(best)
    return _median(vec_ms), _median(loop_ms)


def bench_protocol(seq: str, model: str, jobs: int, cache: str | None) -> float:
    """Wall time (s) of a fresh ffinit-eval run over all three methods."""
    from app.cli_eval import main

    with tempfile.TemporaryDirectory() as d:
        argv = ["--seq", seq, "--methods", ",".join(METHODS), "--model", model,
                "--out", str(Path(d) / "out"), "--jobs", str(jobs), "--no-progress"]  # fmt: skip
        if cache:
            argv += ["--cache", cache]
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):  # the summary is not the benchmark
            code = main(argv)
        wall = time.perf_counter() - t0
        if code != 0:
            raise SystemExit(f"ffinit-eval exited with {code}")
    return wall


def print_stage_table(stages: dict, success: dict, n: int) -> None:
    keys = sorted({k for m in METHODS for k in stages[m]}, key=lambda k: (k == "total", k))
    print(f"\nStage medians over {n} windows (ms); successes per method in the last row")
    print(f"{'stage':<22}" + "".join(f"{m:>12}" for m in METHODS))
    for k in keys:
        cells = "".join(f"{_median(stages[m].get(k, [])):>12.2f}" for m in METHODS)
        print(f"{k:<22}{cells}")
    print(f"{'successes':<22}" + "".join(f"{success[m]:>12d}" for m in METHODS))
    total = {m: _median(stages[m].get("total", [])) for m in METHODS}
    if total["dongsi"] and np.isfinite(total["dongsi"]):
        print(f"\nratio FF / Dong-Si (whole attempt): {total['ff'] / total['dongsi']:.2f}")
        print(f"ratio SC / Dong-Si (whole attempt): {total['sc'] / total['dongsi']:.2f}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seq", default="room1")
    p.add_argument("--model", default="vggt")
    p.add_argument("--windows", type=int, default=20)
    p.add_argument("--step", type=float, default=0.5, help="s between benchmark windows")
    p.add_argument("--cache", default=None)
    p.add_argument("--skip-protocol", action="store_true")
    args = p.parse_args(argv)

    from ffinit_core.options import InitConfig
    from ffinit_core.session import load_sequence

    seq = load_sequence(args.seq)
    L = InitConfig.for_dataset(seq.dataset).window_s
    times = window_times(seq, args.windows, L, args.step)
    print(f"{args.seq}: {seq.duration_s:.1f} s, {len(times)} windows, model {args.model}")
    res = bench_stages(seq, times, args.model, args.cache)
    print_stage_table(res["stages"], res["success"], len(times))
    rs = bench_ransac(res["systems"])
    if rs is None:
        print("\nRANSAC: no loop version (ffinit_core.init.ransac.run_ransac_loop) to compare")
    else:
        print(f"\nRANSAC on {len(res['systems'])} ff systems: vectorized {rs[0]:.2f} ms, "
              f"loop {rs[1]:.2f} ms, vectorized / loop = {rs[0] / rs[1]:.3f}")  # fmt: skip
    if not args.skip_protocol:
        for jobs in (1, 2):
            wall = bench_protocol(args.seq, args.model, jobs, args.cache)
            print(f"whole protocol ffinit-eval --seq {args.seq} (3 methods, jobs {jobs}): "
                  f"{wall:.1f} s")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
