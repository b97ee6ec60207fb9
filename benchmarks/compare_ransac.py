"""RANSAC of the working tree vs REV on the same windows: inlier sets, iterations, estimates.

    python benchmarks/compare_ransac.py --against main [--seqs room1,lowtex] [--every 2]

Each tree (REV in a temporary git worktree) runs, on its own code, the FF linear stage on
every --every-th window of each sequence for emulated vggt and pi3, with ransac_select
inliers, residual and 2 samples per frame: ``run_ransac`` and the solve on its inliers
(RANSAC's last refit when it returns one). Prints how many runs have the same inlier mask,
iteration count and inlier ratio, and the largest relative difference of the final x.
"""

from __future__ import annotations

import argparse
import os
import pickle
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _worker(out: str, seqs: list[str], every: int) -> None:
    """Pickle {(seq, model, t_ns, variant): (mask, iterations, ratio, x) or reason}."""

    def editable(finder: object) -> bool:  # only this tree's code (as bench_speed's worker)
        return "editable" in getattr(finder, "__name__", type(finder).__name__).lower()

    sys.meta_path[:] = [f for f in sys.meta_path if not editable(f)]
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_linear import Bench

    runs = {}
    for seq in seqs:
        for model in ("vggt", "pi3"):
            bench = Bench(seq, model, "wall")
            cfg0 = bench.cfg
            variants = {"inliers": cfg0, "residual": cfg0.replace(ransac_select="residual"),
                        "two per frame": cfg0.replace(ransac_samples_per_frame=2)}  # fmt: skip
            for t in bench.seq.frames.t_ns[20::every]:
                got = bench.inputs(int(t))
                if got is None:
                    continue
                _, pre, pred = got
                samples = bench.sampling.sample_points(pred, bench.grid, cfg0)
                if isinstance(samples, bench.Failure):
                    continue
                system = bench.linear.build_linear_system(samples, pre, bench.seq.calib, cfg0)
                for name, cfg in variants.items():
                    bench.cfg = cfg
                    rr = bench.ransac.run_ransac(system, samples, cfg)
                    key = (seq, model, int(t), name)
                    if isinstance(rr, bench.Failure):
                        runs[key] = rr.reason
                        continue
                    x = bench.linear_ransac(samples, pre)
                    runs[key] = (rr.inlier_mask, rr.iterations, rr.inlier_ratio, x)
    with open(out, "wb") as f:
        pickle.dump(runs, f)


def _compare(old: dict, new: dict) -> None:
    if old.keys() != new.keys():
        print(f"different runs: {len(old.keys() ^ new.keys())} keys in only one tree")
    same = with_x = 0
    worst = (0.0, None)
    norm_worst = 0.0
    for key in old.keys() & new.keys():
        a, b = old[key], new[key]
        if isinstance(a, str) or isinstance(b, str):
            same += int(a == b)
            continue
        if not (np.array_equal(a[0], b[0]) and a[1] == b[1] and a[2] == b[2]):
            print(f"  differs: {key}: iterations {a[1]} / {b[1]}, ratio {a[2]:.4f} / {b[2]:.4f}")
            continue
        same += 1
        if isinstance(a[3], str) or isinstance(b[3], str):
            continue
        with_x += 1
        rel = np.abs(a[3] - b[3]) / np.maximum(np.abs(a[3]), 1e-300)
        if rel.max() > worst[0]:
            worst = (float(rel.max()), key)
        norm_worst = max(norm_worst, float(np.linalg.norm(a[3] - b[3]) / np.linalg.norm(a[3])))
    n = len(old.keys() & new.keys())
    print(f"{n} RANSAC runs: same outcome (refusal, or inlier mask + iterations + inlier "
          f"ratio) {same}/{n}")  # fmt: skip
    print(f"final x over {with_x} runs: max relative difference {norm_worst:.3g} (norm), "
          f"{worst[0]:.3g} per component (at {worst[1]})")  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--against", help="git revision of the old code")
    ap.add_argument("--seqs", default="room1,lowtex")
    ap.add_argument("--every", type=int, default=2)
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args()
    seqs = [s for s in args.seqs.split(",") if s]
    if args.worker:
        _worker(args.worker, seqs, args.every)
        return 0
    if not args.against:
        ap.error("--against REV is required")
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_speed import old_tree

    tmp = Path(tempfile.mkdtemp(prefix="ffinit-compare-ransac-"))
    with old_tree(args.against, "ffinit-compare-ransac-") as tree:
        for name, root in (("old", tree), ("new", ROOT)):
            cmd = [sys.executable, str(ROOT / "benchmarks" / "compare_ransac.py"),
                   "--worker", str(tmp / f"{name}.pkl"), "--seqs", args.seqs,
                   "--every", str(args.every)]  # fmt: skip
            subprocess.run(cmd, cwd=root, env={**os.environ, "PYTHONPATH": str(root)}, check=True)
    runs = {}
    for name in ("old", "new"):
        with open(tmp / f"{name}.pkl", "rb") as f:
            runs[name] = pickle.load(f)
    shutil.rmtree(tmp, ignore_errors=True)
    print(f"old = {args.against}, new = working tree; sequences {args.seqs}, every "
          f"{args.every}-th window, vggt and pi3, select inliers / residual / 2 per "
          "frame")  # fmt: skip
    _compare(runs["old"], runs["new"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
