"""Median timings of the linear stage and of the emulator (DESIGN §10 targets).

For many windows of a sequence: sampling, building the linear system, the constrained solve,
batched RANSAC and the plain-loop RANSAC (same subsets, same answer), their ratio, and the
emulator's 5-frame prediction (warm: true depth cached; cold: depth PNGs read).

    python benchmarks/bench_linear.py [--seq room1] [--windows 40] [--repeat 5] [--model vggt]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def _median_ms(fn, repeat: int) -> tuple[float, object]:
    out, ts = None, []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        ts.append(1e3 * (time.perf_counter() - t0))
    return float(np.median(ts)), out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seq", default="room1")
    ap.add_argument("--windows", type=int, default=40)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--model", default="vggt")
    args = ap.parse_args(argv)

    from ffinit_core import imu
    from ffinit_core.camera import model_grid_for
    from ffinit_core.init import linear, ransac, sampling, window
    from ffinit_core.init.records import Failure
    from ffinit_core.models.emulator import Emulator
    from ffinit_core.options import InitConfig
    from ffinit_core.session import load_sequence
    from ffinit_core.types import NS_PER_S

    seq = load_sequence(args.seq)
    cfg = InitConfig.for_dataset(seq.dataset, model=args.model)
    grid = model_grid_for(seq)
    times = seq.t0_ns + (np.linspace(1.0, seq.duration_s - 0.01, args.windows) * NS_PER_S)
    rows: dict[str, list[float]] = {
        k: []
        for k in ("sampling", "linear", "ransac", "ransac_loop", "total", "emu_warm", "emu_cold")
    }
    loop_cfg = cfg.replace(ransac_early_stop=1.0)  # both run all 200 hypotheses here
    n_used = 0
    for t in times.astype(np.int64):
        win = window.select_window(seq, int(t), cfg)
        if isinstance(win, Failure):
            continue
        pre = imu.preintegrate_window(seq.imu, win.t_ns, None, None, seq.calib.imu_noise)
        cold = Emulator(seq, args.model, seed=cfg.seed)
        t0 = time.perf_counter()
        pred = cold.predict(win.images, grid, win.t_ns)
        rows["emu_cold"].append(1e3 * (time.perf_counter() - t0))
        ms, _ = _median_ms(lambda c=cold, w=win: c.predict(w.images, grid, w.t_ns), args.repeat)
        rows["emu_warm"].append(ms)

        ms_s, samples = _median_ms(lambda p=pred: sampling.sample_points(p, grid, cfg), args.repeat)
        if isinstance(samples, Failure):
            continue

        def lin(s=samples, p=pre):
            system = linear.build_linear_system(s, p, seq.calib, cfg)
            return system, linear.solve_system(system, None, cfg.gravity)

        ms_l, (system, _) = _median_ms(lin, args.repeat)
        ms_r, _ = _median_ms(
            lambda sy=system, s=samples: ransac.run_ransac(sy, s, cfg), args.repeat
        )
        ms_rb, _ = _median_ms(
            lambda sy=system, s=samples, c=loop_cfg: ransac.run_ransac(sy, s, c), args.repeat
        )
        ms_rl, _ = _median_ms(
            lambda sy=system, s=samples, c=loop_cfg: ransac.run_ransac_loop(sy, s, c), 1
        )
        rows["sampling"].append(ms_s)
        rows["linear"].append(ms_l)
        rows["ransac"].append(ms_r)
        rows["ransac_loop"].append(ms_rl / max(ms_rb, 1e-9))
        rows["total"].append(ms_s + ms_l + ms_r)
        n_used += 1
    print(
        f"{seq.name}: {n_used} windows, K={cfg.sampling.K}, N={cfg.window.keyframes}, "
        f"{cfg.ransac.iterations} RANSAC iterations, model {args.model}"
    )
    print(f"{'stage':34s} {'median ms':>10s} {'p90 ms':>8s}")
    labels = {
        "sampling": "sampling",
        "linear": "linear system + constrained solve",
        "ransac": "RANSAC (batched, early stop)",
        "total": "sampling + linear + RANSAC",
        "emu_warm": "emulator 5 frames (warm)",
        "emu_cold": "emulator 5 frames (cold: PNGs)",
    }
    for key, label in labels.items():
        v = np.array(rows[key])
        print(f"{label:34s} {np.median(v):10.2f} {np.percentile(v, 90):8.2f}")
    ratio = np.array(rows["ransac_loop"])
    print(f"RANSAC loop / batched, 200 hypotheses: median ratio {np.median(ratio):.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
