"""Calibrate the emulator's camera-head pose error (head_rot_deg, head_trans_rel) against the
paper's "LC (1s)" row (Tab. tumvi_ablation: linear gravity 1.25 deg, velocity 0.21 m/s,
scale 13.73 %, SR 40.0 %) on the room1 sample, and show what the same error does at 0.5 s
(the paper: LC fails to initialize there; a prediction here, not calibrated).

Runs LC's linear stage only (the model's camera poses of the 5 keyframes, the gyroscope bias,
VINS-Mono's alignment and gravity refinement: ffinit_core/baselines/lc.py) over windows of
room1 every --step seconds; prints, per setting, how many windows pass the alignment's checks
and the mean errors of those (the paper's numbers are means over successful attempts). Only
the emulator's head error is varied, never the solver; the maps (FF's input) do not change.

    python benchmarks/calibrate_lc_head.py [--seq room1] [--step 0.5] [--profile vggt]
        [--rot 0 0.1 0.3] [--trans 0 0.002 0.003 0.004]
"""

from __future__ import annotations

import argparse
import itertools
import sys

import numpy as np

PAPER_LC_1S = (1.25, 0.21, 13.73, 40.0)  # gravity deg, velocity m/s, linear scale %, SR %


def lc_linear(seq, model, cfg, t_new_ns: int):
    """(errors dict | None, failure reason | None) of LC's linear stage at one window."""
    from ffinit_core.baselines.lc import align, gyro_bias
    from ffinit_core.camera import model_grid_for
    from ffinit_core.imu import preintegrate_window
    from ffinit_core.init import metrics, window
    from ffinit_core.init.records import Failure
    from ffinit_core.models.base import camera_poses

    win = window.select_window(seq, t_new_ns, cfg)
    if isinstance(win, Failure):
        return None, win.reason
    pre = preintegrate_window(seq.imu, win.t_ns, None, None, seq.calib.imu_noise, cfg.gravity)
    pred = model.predict(win.images, model_grid_for(seq), win.t_ns)
    R, p = camera_poses(pred)
    _, pre_b, _ = gyro_bias(R, pre, seq.imu, win.t_ns, seq.calib, cfg.gravity)
    al = align(R, p, pre_b, seq.calib, cfg)
    if isinstance(al, Failure):
        return None, al.reason
    truth = metrics.window_truth(seq, win, pred)
    return {
        "gravity": metrics.gravity_error_deg(al.g_I0, truth.g_I0),
        "velocity": metrics.velocity_error_mps(al.v_k[0], truth.v_I0),
        "scale": metrics.scale_error_pct(al.scale, truth.scale),
    }, None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seq", default="room1")
    ap.add_argument("--step", type=float, default=0.5)
    ap.add_argument("--profile", default="vggt")
    ap.add_argument("--rot", type=float, nargs="+", default=[0.0, 0.1, 0.3])
    ap.add_argument("--trans", type=float, nargs="+", default=[0.0, 0.002, 0.003, 0.004])
    ap.add_argument("--windows", type=float, nargs="+", default=[1.0, 0.5])
    args = ap.parse_args(argv)

    from ffinit_core.models.emulator import Emulator
    from ffinit_core.options import InitConfig
    from ffinit_core.session import load_sequence

    seq = load_sequence(args.seq)
    g, v, s, sr = PAPER_LC_1S
    print(f"paper LC (1s), TUM-VI: gravity {g} deg, velocity {v} m/s, scale {s} %, SR {sr} %")
    print("window  head_rot  head_trans | pass   gravity  velocity  scale | reasons")
    for L, rot, trans in itertools.product(args.windows, args.rot, args.trans):
        cfg = InitConfig.for_dataset(seq.dataset, window=L)
        over = {"head_rot_deg": rot, "head_trans_rel": trans}
        model = Emulator(seq, args.profile, overrides=over)
        times = np.arange(seq.t0_ns + int((L + 0.1) * 1e9), seq.frames.t_ns[-1], args.step * 1e9)
        rows, reasons = [], {}
        for t in times:
            err, why = lc_linear(seq, model, cfg, int(t))
            if err is None:
                reasons[why] = reasons.get(why, 0) + 1
            else:
                rows.append((err["gravity"], err["velocity"], err["scale"]))
        m = np.mean(rows, axis=0) if rows else [np.nan] * 3
        print(f"{L:5.2f}   {rot:7.2f}   {trans:9.4f} | {len(rows):3d}/{len(times):3d} "
              f"{m[0]:7.2f}   {m[1]:7.3f}  {m[2]:6.1f} | {reasons}", flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
