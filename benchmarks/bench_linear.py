"""Median timings of the linear stage and of the emulator (DESIGN §10 targets).

For many windows of a sequence: sampling, the linear solve alone (build the system and solve
on all samples: RANSAC off), batched RANSAC alone, linear + RANSAC as the FF stage runs them
(build, RANSAC, the solve on the inliers unless RANSAC's last refit already is it) and the
issue-16 ratio (linear + RANSAC) / linear (target <= 2); the plain-loop RANSAC (same
subsets, same answer) against the batched one, and the emulator's 5-frame prediction (warm:
true depth cached; cold: depth PNGs read).

    python benchmarks/bench_linear.py [--seq room1] [--windows 40] [--repeat 5] [--model vggt]
           [--clock wall|cpu] [--against REV]

--against REV checks REV out in a temporary git worktree and times old and new code on the
same windows in alternation (one worker process per tree, as ``bench_speed.py``), printing
the medians of both, new / old, and the ratio (linear + RANSAC) / linear of each. --clock
cpu times in process CPU time (robust on a machine shared with other jobs).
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
#: The stages a worker times (medians over --repeat calls, ms).
STAGES = ("sampling", "linear", "ransac", "linear + ransac")
#: issue 16: (linear + RANSAC) / linear alone at most this
RATIO_TARGET = 2.0


def _median_ms(fn, repeat: int, clock=time.perf_counter) -> tuple[float, object]:
    out, ts = None, []
    for _ in range(repeat):
        t0 = clock()
        out = fn()
        ts.append(1e3 * (clock() - t0))
    return float(np.median(ts)), out


class Bench:
    """One sequence and model on this tree's code: the inputs of a window and their timings."""

    def __init__(self, seq_name: str, model: str, clock: str):
        import ffinit_core.sim  # noqa: F401 - registers the sample renderer
        from ffinit_core import imu
        from ffinit_core.camera import model_grid_for
        from ffinit_core.init import linear, ransac, sampling, window
        from ffinit_core.init.records import Failure
        from ffinit_core.io.catalog import load_sequence
        from ffinit_core.models.emulator import Emulator

        try:
            from ffinit_core.options import InitConfig
        except ImportError:  # the code before the architecture change
            from ffinit_core.init.config import InitConfig
        self.imu, self.linear, self.ransac, self.sampling, self.window = (
            imu, linear, ransac, sampling, window
        )  # fmt: skip
        self.Failure, self.Emulator = Failure, Emulator
        self.seq = load_sequence(seq_name)
        self.model = model
        self.cfg = InitConfig.for_dataset(self.seq.dataset, model=model)
        self.grid = model_grid_for(self.seq)
        self.emulator = self.Emulator(self.seq, model, seed=self.cfg.seed)
        self.clock = time.process_time if clock == "cpu" else time.perf_counter

    def inputs(self, t_ns: int):
        """(window, preintegration, prediction) of the window ending at t_ns, or None."""
        win = self.window.select_window(self.seq, int(t_ns), self.cfg)
        if isinstance(win, self.Failure):
            return None
        pre = self.imu.preintegrate_window(
            self.seq.imu, win.t_ns, None, None, self.seq.calib.imu_noise
        )
        images = win.keyframe_images() if hasattr(win, "keyframe_images") else win.images
        return win, pre, self.emulator.predict(images, self.grid, win.t_ns)

    def linear_ransac(self, samples, pre):
        """The FF stage's linear part with RANSAC: build, RANSAC, the solve on the inliers
        (skipped when RANSAC's result carries the refit on exactly them)."""
        lin, cfg = self.linear, self.cfg
        system = lin.build_linear_system(samples, pre, self.seq.calib, cfg)
        rr = self.ransac.run_ransac(system, samples, cfg)
        if isinstance(rr, self.Failure):
            return rr
        x = getattr(rr, "x", None)
        return x if x is not None else lin.solve_system(system, rr.inlier_mask, cfg.gravity)

    def stage_times(self, pred, pre, repeat: int) -> tuple[dict[str, float], object, object]:
        """Medians (ms) of STAGES for one window; (times, samples, system) or ({}, .., None)
        when the window gives too few samples."""
        lin, cfg, clock = self.linear, self.cfg, self.clock
        ms_s, samples = _median_ms(
            lambda: self.sampling.sample_points(pred, self.grid, cfg), repeat, clock
        )
        if isinstance(samples, self.Failure):
            return {}, samples, None

        def alone():
            system = lin.build_linear_system(samples, pre, self.seq.calib, cfg)
            return system, lin.solve_system(system, None, cfg.gravity)

        ms_l, (system, _) = _median_ms(alone, repeat, clock)
        ms_r, _ = _median_ms(lambda: self.ransac.run_ransac(system, samples, cfg), repeat, clock)
        ms_lr, _ = _median_ms(lambda: self.linear_ransac(samples, pre), repeat, clock)
        times = {"sampling": ms_s, "linear": ms_l, "ransac": ms_r, "linear + ransac": ms_lr}
        return times, samples, system


# ---------------------------------------------------------------------- --against
def _worker(seq: str, model: str, clock: str, repeat: int) -> None:
    """Answer {"t_ns"} lines with {"times": {stage: ms}} (empty when the window is skipped)."""

    def editable(finder: object) -> bool:  # only this tree's code (as bench_speed's worker)
        return "editable" in getattr(finder, "__name__", type(finder).__name__).lower()

    sys.meta_path[:] = [f for f in sys.meta_path if not editable(f)]
    bench = Bench(seq, model, clock)
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        got = bench.inputs(json.loads(line)["t_ns"])
        times = {} if got is None else bench.stage_times(got[2], got[1], repeat)[0]
        print(json.dumps({"times": times}), flush=True)


def _against(args) -> int:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_speed import old_tree

    procs = {}
    with old_tree(args.against, "ffinit-bench-linear-") as tree:
        for name, root in (("old", tree), ("new", ROOT)):
            cmd = [sys.executable, str(ROOT / "benchmarks" / "bench_linear.py"), "--worker",
                   "--seq", args.seq, "--model", args.model, "--clock", args.clock,
                   "--repeat", str(args.repeat)]  # fmt: skip
            env = {**os.environ, "PYTHONPATH": str(root)}
            procs[name] = subprocess.Popen(cmd, cwd=root, env=env, stdin=subprocess.PIPE,
                                           stdout=subprocess.PIPE, text=True)  # fmt: skip
            json.loads(procs[name].stdout.readline())
        bench = Bench(args.seq, args.model, args.clock)  # only for the window times
        seq = bench.seq
        times = seq.t0_ns + np.linspace(1.0, seq.duration_s - 0.01, args.windows) * 1e9
        rows = {w: {k: [] for k in STAGES} for w in ("old", "new")}
        ratios = {"old": [], "new": []}
        for k, t in enumerate(times.astype(np.int64)):
            order = ["old", "new"] if k % 2 == 0 else ["new", "old"]
            got = {}
            for name in order:
                procs[name].stdin.write(json.dumps({"t_ns": int(t)}) + "\n")
                procs[name].stdin.flush()
                got[name] = json.loads(procs[name].stdout.readline())["times"]
            if not (got["old"] and got["new"]):
                continue
            for name, tm in got.items():
                for key in STAGES:
                    rows[name][key].append(tm[key])
                ratios[name].append(tm["linear + ransac"] / tm["linear"])
        for p in procs.values():
            p.stdin.close()
            p.wait(timeout=30)
    n = len(ratios["new"])
    print(f"{args.seq}, model {args.model}: {n} windows, old = {args.against}, new = working "
          f"tree, alternated; medians over windows of per-window medians of {args.repeat} "
          f"calls, ms ({args.clock} clock)")  # fmt: skip
    print(f"  {'stage':<34}{'old':>9}{'new':>9}{'new/old':>9}")
    labels = {"sampling": "sampling", "linear": "linear alone (RANSAC off)",
              "ransac": "RANSAC alone",
              "linear + ransac": "linear + RANSAC (FF stage)"}  # fmt: skip
    for key, label in labels.items():
        a, b = statistics.median(rows["old"][key]), statistics.median(rows["new"][key])
        print(f"  {label:<34}{a:>9.3f}{b:>9.3f}{b / a:>9.2f}")
    for name in ("old", "new"):
        med = {key: statistics.median(v) for key, v in rows[name].items()}
        lr = med["linear + ransac"] / med["linear"]
        verdict = "holds" if lr <= RATIO_TARGET else "MISSED"
        print(f"  (linear + RANSAC) / linear, {name}: {lr:.2f} (ratio of the medians; median of "
              f"per-window ratios {statistics.median(ratios[name]):.2f}; target <= "
              f"{RATIO_TARGET:g}: {verdict})")  # fmt: skip
    return 0


# ---------------------------------------------------------------------- this tree alone
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seq", default="room1")
    ap.add_argument("--windows", type=int, default=40)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--model", default="vggt")
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                    help="wall clock, or the process's CPU time (loaded machine)")  # fmt: skip
    ap.add_argument("--against", help="git revision of the old code (tag, commit)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        _worker(args.seq, args.model, args.clock, args.repeat)
        return 0
    if args.against:
        return _against(args)

    bench = Bench(args.seq, args.model, args.clock)
    seq, cfg, grid, clock = bench.seq, bench.cfg, bench.grid, bench.clock
    times = seq.t0_ns + np.linspace(1.0, seq.duration_s - 0.01, args.windows) * 1e9
    rows: dict[str, list[float]] = {
        k: [] for k in (*STAGES, "ransac_loop", "total", "emu_warm", "emu_cold")
    }
    loop_cfg = cfg.replace(ransac_early_stop=1.0)  # both run all 200 hypotheses here
    n_used = 0
    for t in times.astype(np.int64):
        got = bench.inputs(int(t))
        if got is None:
            continue
        win, pre, _ = got
        cold = bench.Emulator(seq, args.model, seed=cfg.seed)
        images = win.keyframe_images() if hasattr(win, "keyframe_images") else win.images
        t0 = clock()
        pred = cold.predict(images, grid, win.t_ns)
        rows["emu_cold"].append(1e3 * (clock() - t0))
        ms, _ = _median_ms(
            lambda c=cold, w=win, im=images: c.predict(im, grid, w.t_ns), args.repeat, clock
        )
        rows["emu_warm"].append(ms)
        tm, samples, system = bench.stage_times(pred, pre, args.repeat)
        if system is None:
            continue
        ms_rb, _ = _median_ms(
            lambda sy=system, s=samples: bench.ransac.run_ransac(sy, s, loop_cfg),
            args.repeat,
            clock,
        )
        ms_rl, _ = _median_ms(
            lambda sy=system, s=samples: bench.ransac.run_ransac_loop(sy, s, loop_cfg), 1, clock
        )
        for key in STAGES:
            rows[key].append(tm[key])
        rows["ransac_loop"].append(ms_rl / max(ms_rb, 1e-9))
        rows["total"].append(tm["sampling"] + tm["linear + ransac"])
        n_used += 1
    print(
        f"{seq.name}: {n_used} windows, K={cfg.sampling.K}, N={cfg.window.keyframes}, "
        f"{cfg.ransac.iterations} RANSAC iterations, model {args.model} ({args.clock} clock)"
    )
    print(f"{'stage':34s} {'median ms':>10s} {'p90 ms':>8s}")
    labels = {
        "sampling": "sampling",
        "linear": "linear alone (system + solve)",
        "ransac": "RANSAC (batched, early stop)",
        "linear + ransac": "linear + RANSAC (FF stage)",
        "total": "sampling + linear + RANSAC",
        "emu_warm": "emulator 5 frames (warm)",
        "emu_cold": "emulator 5 frames (cold: PNGs)",
    }
    for key, label in labels.items():
        v = np.array(rows[key])
        print(f"{label:34s} {np.median(v):10.2f} {np.percentile(v, 90):8.2f}")
    lr = np.median(rows["linear + ransac"]) / np.median(rows["linear"])
    print(f"(linear + RANSAC) / linear: {lr:.2f} (target <= {RATIO_TARGET:g})")
    ratio = np.array(rows["ransac_loop"])
    print(f"RANSAC loop / batched, 200 hypotheses: median ratio {np.median(ratio):.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
