"""Benchmark of the refinement stages on the same windows: FF (+ covariance), SC, Dong-Si.

The pipeline runs once per window (linear stage, RANSAC, KLT) with a recording observer;
the refinements are then timed alone on the recorded inputs, each repeated, and the script
prints median times, their ratios and the median errors of every method.

    python benchmarks/bench_refine.py --seq room1 --model perfect --windows 12.5 20 30

Last measured (docs/refinement.md): FF + covariance ~13 ms CPU median on vggt, ~6.5 ms on
perfect.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from functools import partial
from typing import Any

import numpy as np

from ffinit_core.baselines.dongsi import dongsi_linear, in_front
from ffinit_core.baselines.feature_ba import refine_features
from ffinit_core.camera import model_grid_for
from ffinit_core.features.klt import track_klt
from ffinit_core.init.covariance import newest_covariance
from ffinit_core.init.records import Failure, RefinedSolution
from ffinit_core.init.refine_ff import refine_ff
from ffinit_core.init.refine_sc import refine_sc
from ffinit_core.init.regions import compute_regions
from ffinit_core.options import InitConfig
from ffinit_core.session import load_sequence


class Recorder:
    """Observer keeping the last record of every stage."""

    def __init__(self) -> None:
        self.records: dict[str, Any] = {}

    def on_stage(self, stage: str, record: Any) -> None:
        self.records[stage] = record


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    c = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def _median_ms(fn, repeats: int) -> tuple[float, Any]:
    """Median CPU time of this process (ms): the machine is shared, and gtsam here is
    single-threaded, so CPU time is the stable measure; wall time is printed at the end."""
    times, out = [], None
    for _ in range(repeats):
        t, w = time.process_time(), time.perf_counter()
        out = fn()
        times.append((time.process_time() - t) * 1e3)
        WALL.append((time.perf_counter() - w) * 1e3 - times[-1])
    return statistics.median(times), out


WALL: list[float] = []  # wall minus CPU time of every timed call (waiting for the CPU)


def capture(seq, t_s: float, config: InitConfig):
    """Inputs of the refinement for the window ending at t_s (None if the linear stage fails)."""
    from ffinit_core.pipeline import initialize

    rec = Recorder()
    result = initialize(seq, seq.t0_ns + int(t_s * 1e9), config, observers=[rec])
    r = rec.records
    if result.linear is None or "ransac" not in r or "samples" not in r:
        reason = result.failure.reason if result.failure else "no linear solution"
        print(f"  t={t_s}: skipped ({reason})")
        return None
    inliers = r["samples"].subset(r["ransac"].inlier_mask)
    return {
        "window": r["window"],
        "preint": r["preintegration"],
        "prediction": r["prediction"],
        "inliers": inliers,
        "linear": result.linear,
        "truth": result.truth,
    }


def _dongsi(win, pre, tracks, config, calib, camera):
    """Dong-Si's closed form and VI-BA on the keyframe KLT tracks (the registered method
    tracks every frame and picks its own poses; here its stages on SC's inputs)."""
    uv = np.stack([(tracks.pixels[..., 0] - camera.cx) / camera.fx,
                   (tracks.pixels[..., 1] - camera.cy) / camera.fy], -1)  # fmt: skip
    uv[~tracks.valid] = np.nan
    out = dongsi_linear(uv, pre, calib, config)
    if isinstance(out, Failure):
        return out
    lin, info = out
    front = in_front(info["landmarks_I0"], calib, config)
    if isinstance(front, Failure):
        return front
    L_G = info["landmarks_I0"][front] @ lin.R_G_I0.T
    scale_px = np.full(uv[front].shape[:2], camera.fx)
    ba = refine_features("dongsi", uv[front], pre, lin, L_G, calib, config, scale_px)
    return ba if isinstance(ba, Failure) else ba.refined


def bench_window(cap: dict, config: InitConfig, calib, camera, repeats: int) -> list:
    """[(ms, solution)] of FF, covariance, SC and Dong-Si (incl. its linear solve)."""
    win, pre, inl, lin = cap["window"], cap["preint"], cap["inliers"], cap["linear"]
    regions = compute_regions(inl.points_C0, config.refine.grid_n)
    ff = _median_ms(partial(refine_ff, win, pre, inl, lin, regions, config, calib, camera), repeats)
    cov = _median_ms(partial(newest_covariance, ff[1], config), repeats)
    tracks = track_klt(win.images, config.klt)
    sc_args = (win, pre, inl, lin, regions, tracks, cap["prediction"], config, calib, camera)
    sc = _median_ms(partial(refine_sc, *sc_args), max(1, repeats // 2))
    ds = _median_ms(partial(_dongsi, win, pre, tracks, config, calib, camera), max(1, repeats // 2))
    return [ff, cov, sc, ds]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seq", default="room1")
    ap.add_argument("--model", default="perfect")
    ap.add_argument("--windows", type=float, nargs="+", default=[12.5, 15.0, 20.0, 25.0, 30.0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    seq = load_sequence(args.seq)
    camera = model_grid_for(seq)
    calib = seq.calib
    base = InitConfig.for_dataset(seq.dataset, model=args.model)
    rows: dict[str, list] = {m: [] for m in ("ff", "ff+cov", "sc", "dongsi")}
    errs: dict[str, list] = {m: [] for m in ("linear", "ff", "sc", "dongsi")}
    for t_s in args.windows:
        cap = capture(seq, t_s, base)
        if cap is None:
            continue
        (t_ff, ff), (t_cov, _), (t_sc, sc), (t_ds, ds) = bench_window(
            cap, base, calib, camera, args.repeats
        )
        lin, truth = cap["linear"], cap["truth"]
        rows["ff"].append(t_ff)
        rows["ff+cov"].append(t_ff + t_cov)
        rows["sc"].append(t_sc)
        rows["dongsi"].append(t_ds)
        line = f"  t={t_s:5.1f}: ff {t_ff:6.1f} ms (+cov {t_cov:4.1f})"
        line += f"  sc {t_sc:7.1f}  dongsi {t_ds:7.1f}"
        if truth is not None:
            errs["linear"].append(_angle_deg(lin.g_I0, truth.g_I0))
            for name, sol in (("ff", ff), ("sc", sc), ("dongsi", ds)):
                ok = isinstance(sol, RefinedSolution)
                errs[name].append(_angle_deg(sol.g_I0, truth.g_I0) if ok else float("nan"))
            line += "  gravity err deg: " + " ".join(f"{k} {v[-1]:.3f}" for k, v in errs.items())
        print(line)
        sys.stdout.flush()
    if not rows["ff"]:
        print("no window reached the refinement")
        return 1
    med = {k: statistics.median(v) for k, v in rows.items()}
    print(f"\nmedian CPU time over {len(rows['ff'])} windows ({args.seq}, model {args.model}):")
    for k, v in med.items():
        print(f"  {k:7s} {v:8.1f} ms")
    print(f"  ratio sc / ff+cov     {med['sc'] / med['ff+cov']:.1f}")
    print(f"  ratio dongsi / ff+cov {med['dongsi'] / med['ff+cov']:.1f}")
    print("  target ff+cov <= 15 ms (want <= 10 ms):", "met" if med["ff+cov"] <= 15 else "NOT met")
    print(f"  (wall time exceeded CPU time by {statistics.median(WALL):.1f} ms median: load)")
    if errs["linear"]:
        print("median gravity error (deg): " + ", ".join(
            f"{k} {np.nanmedian(v):.3f}" for k, v in errs.items()
        ))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
