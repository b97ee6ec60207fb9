"""Calibrate the emulator's vggt / pi3 profiles against the paper's linear-stage errors.

Runs the linear stage (method ff, the product's pipeline) of each profile over windows of the
room1 sample (TUM-VI rig, 5 keyframes, 0.5 s) and prints mean errors next to the paper's
TUM-VI numbers (Tab. tumvi_ablation and Tab. pi3_ablation, rows "Pts. 100"): VGGT 2.97 deg,
0.39 m/s, 42.48 % linear scale, 25.72 % refined scale, 94.7 % success; pi3 1.80 deg,
0.27 m/s, 26.82 %, 20.68 %, 92.0 %. Only the emulator's error parameters are tuned
(ffinit_core/models/profiles.py), never the solver. The refined scale and the success rate
(FF, the default method) are printed as a check, not tuned.

    python benchmarks/calibrate_emulator.py [--seq room1] [--step 0.5] [--profiles vggt pi3]
        [--set vggt.pose_rot_deg=1.2 ...]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

PAPER = {  # TUM-VI means: linear gravity deg, velocity m/s, scale %; FF scale %; success %
    "vggt": (2.97, 0.39, 42.48, 25.72, 94.7),
    "pi3": (1.80, 0.27, 26.82, 20.68, 92.0),
    "perfect": (0.0, 0.0, 0.0, 0.0, None),
}


def run_profile(
    seq, profile: str, times_ns, overrides: dict, seed: int = 0, bias: str = "zero"
) -> dict:
    from ffinit_core.models.emulator import Emulator
    from ffinit_core.options import InitConfig
    from ffinit_core.pipeline import initialize

    cfg = InitConfig.for_dataset(seq.dataset, model=profile, seed=seed, bias=bias)
    model = Emulator(seq, profile, seed=seed, overrides=overrides)
    rows, reasons, refined, successes = [], {}, [], 0
    t0 = time.perf_counter()
    for t in times_ns:
        res = initialize(seq, int(t), cfg, model=model)
        e = res.errors
        if e.get("gravity_deg_linear") is not None:
            rows.append(
                (
                    e["gravity_deg_linear"],
                    e["velocity_mps_linear"],
                    e["scale_pct_linear"],
                    res.linear_info.get("inlier_ratio") or np.nan,
                )
            )
        if e.get("scale_pct_refined") is not None:
            refined.append(e["scale_pct_refined"])
        successes += bool(res.success)
        if not res.success:
            reasons[res.failure.reason] = reasons.get(res.failure.reason, 0) + 1
    arr = np.array(rows) if rows else np.full((1, 4), np.nan)
    return {
        "n": len(times_ns),
        "n_linear": len(rows),
        "mean": np.nanmean(arr, axis=0),
        "median": np.nanmedian(arr, axis=0),
        "reasons": reasons,
        "refined_scale": float(np.mean(refined)) if refined else np.nan,
        "success_pct": 100.0 * successes / max(len(times_ns), 1),
        "seconds": time.perf_counter() - t0,
    }


def _parse_sets(items: list[str]) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for item in items:
        key, _, value = item.partition("=")
        prof, _, field = key.partition(".")
        out.setdefault(prof, {})[field] = (
            float(value) if value not in ("true", "false") else (value == "true")
        )
    return out


def _fmt(x, spec: str) -> str:
    return "-" if x is None or not np.isfinite(x) else format(x, spec)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seq", default="room1")
    ap.add_argument("--step", type=float, default=0.5, help="seconds between windows")
    ap.add_argument("--profiles", nargs="+", default=["vggt", "pi3"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", nargs="*", default=[], help="profile.field=value overrides")
    ap.add_argument(
        "--bias",
        choices=("zero", "truth"),
        default="zero",
        help="zero: the paper's linear stage; truth: the map's share of the error",
    )
    args = ap.parse_args(argv)

    from ffinit_core.session import load_sequence
    from ffinit_core.types import NS_PER_S

    seq = load_sequence(args.seq)
    t0 = seq.t0_ns + int(0.5 * NS_PER_S)
    times = np.arange(t0, seq.frames.t_ns[-1], int(args.step * NS_PER_S))
    sets = _parse_sets(args.set)
    print(
        f"sequence {seq.name}: {len(times)} windows of 0.5 s, 5 keyframes, seed {args.seed}, "
        f"bias {args.bias}"
    )
    header = (
        f"{'profile':8s} {'windows':>8s} | {'grav deg':>9s} {'paper':>6s} {'ratio':>6s} | "
        f"{'vel m/s':>8s} {'paper':>6s} {'ratio':>6s} | {'scale %':>8s} {'paper':>6s} "
        f"{'ratio':>6s} | {'inliers':>7s} | {'FF scale %':>10s} {'paper':>6s} | "
        f"{'success':>7s} {'paper':>6s} | median g/v/s"
    )
    print(header)
    print("-" * len(header))
    for prof in args.profiles:
        r = run_profile(seq, prof, times, sets.get(prof, {}), seed=args.seed, bias=args.bias)
        m, med = r["mean"], r["median"]
        paper = PAPER.get(prof, (None,) * 5)
        cells = []
        for k, spec in ((0, ".2f"), (1, ".3f"), (2, ".1f")):
            p = paper[k]
            ratio = m[k] / p if p else None
            cells.append(f"{_fmt(m[k], '9' + spec)} {_fmt(p, '6' + spec)} {_fmt(ratio, '6.2f')}")
        print(
            f"{prof:8s} {r['n_linear']:>3d}/{r['n']:<4d} | "
            + " | ".join(cells)
            + f" | {100 * m[3]:6.1f}% | {_fmt(r['refined_scale'], '10.1f')} "
            + f"{_fmt(paper[3], '6.1f')} | {r['success_pct']:6.1f}% {_fmt(paper[4], '6.1f')} | "
            + f"{med[0]:.2f}/{med[1]:.3f}/{med[2]:.1f}"
        )
        if r["reasons"]:
            print(f"{'':8s} failures: {r['reasons']}  ({r['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
