"""Simulator speed: render ms/frame per scene and rig (median, min), image formation with
and without motion blur against the sharp render (ratios in one run), whole-sequence time
with PNG encoding inline or on a thread, spline fit and IMU synthesis times, and (--room1)
the wall time of rendering the room1 sample.

    python benchmarks/bench_sim.py [--frames 40] [--room1] [--only-blur]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from ffinit_core.sim.imu_synth import synthesize_imu
from ffinit_core.sim.render import Renderer
from ffinit_core.sim.rigs import get_rig
from ffinit_core.sim.scene import build_scene
from ffinit_core.sim.trajectory import handheld, replay

ROOT = Path(__file__).resolve().parents[1]


def _poses(rig, spl, n):
    out = []
    for t in np.linspace(0.0, 9.9, n):
        R = spl.rotation([t]).as_matrix()[0]
        out.append((R @ rig.T_I_C[:3, :3], spl.position([t])[0] + R @ rig.T_I_C[:3, 3]))
    return out


def bench_render(n_frames: int) -> None:
    print(f"{'rig':6} {'scene':11} {'render ms/frame':>16} {'min':>6}")
    for rig_name in ("tumvi", "euroc"):
        rig = get_rig(rig_name)
        spl = handheld(0, 10.0, rig.T_I_C[:3, :3])
        p = spl.position(np.arange(0.0, 10.0, 0.01))
        for kind in ("room", "lowtex", "repetitive", "outdoor"):
            r = Renderer(rig.camera, build_scene(kind, p.min(0), p.max(0), 0))
            ts = []
            for P in _poses(rig, spl, n_frames):
                t0 = time.perf_counter()
                r.render(*P)
                ts.append(time.perf_counter() - t0)
            med = float(np.median(ts))
            print(f"{rig_name:6} {kind:11} {med * 1e3:16.1f} {min(ts) * 1e3:6.1f}")


def bench_blur(n_frames: int) -> None:
    """ms per frame, interleaved frame by frame: the sharp render (Renderer.render), image
    formation without blur (exposure, noise, 8 bits) and with blur, on a room1-like
    handheld motion (TUM-VI rig) and on EuRoC V1_03's fast motion (EuRoC rig)."""
    from ffinit_core.sim.imaging import ImageFormation
    from ffinit_core.sim.spec import normalize_image

    cases = [("tumvi", "handheld", None)]
    v103 = ROOT.parent / "shared" / "data" / "euroc_gt" / "V1_03_difficult.csv"
    if v103.is_file():
        cases.append(("euroc", "V1_03 40-50 s", v103))
    print(f"{'rig':6} {'motion':14} {'sharp ms':>9} {'no-blur ms':>11} {'blur ms':>8} "
          f"{'no-blur/sharp':>14} {'blur/sharp':>11} {'blur px':>8} {'casts':>6}")  # fmt: skip
    for rig_name, label, gt in cases:
        rig = get_rig(rig_name)
        spl = handheld(0, 10.0, rig.T_I_C[:3, :3]) if gt is None else replay(gt, 40.0, 10.0)
        p = spl.position(np.arange(0.0, 10.0, 0.01))
        renderer = Renderer(rig.camera, build_scene("room", p.min(0), p.max(0), 0))
        R_I_C, p_I_C = rig.T_I_C[:3, :3], rig.T_I_C[:3, 3]

        def pose_at(t, spl=spl, R_I_C=R_I_C, p_I_C=p_I_C):
            R = spl.rotation([t]).as_matrix()[0]
            return R @ R_I_C, spl.position([t])[0] + R @ p_I_C

        image = normalize_image({"enabled": True}, rig_name, "room")
        sharp_img = ImageFormation({**image, "blur": False}, renderer, pose_at, 0)
        blur_img = ImageFormation(image, renderer, pose_at, 0)
        ts = {"sharp": [], "noblur": [], "blur": []}
        blur_px, casts = [], []
        for i, t in enumerate(np.linspace(0.5, 9.5, n_frames)):
            t0 = time.perf_counter()
            renderer.render(*pose_at(t))
            t1 = time.perf_counter()
            sharp_img.frame(i, t)
            t2 = time.perf_counter()
            _, _, rec = blur_img.frame(i, t)
            t3 = time.perf_counter()
            ts["sharp"].append(t1 - t0)
            ts["noblur"].append(t2 - t1)
            ts["blur"].append(t3 - t2)
            blur_px.append(rec.blur_px)
            casts.append(rec.renders)
        m = {k: float(np.median(v)) * 1e3 for k, v in ts.items()}
        mean = {k: float(np.mean(v)) * 1e3 for k, v in ts.items()}
        print(
            f"{rig_name:6} {label:14} {m['sharp']:9.1f} {m['noblur']:11.1f} {m['blur']:8.1f} "
            f"{m['noblur'] / m['sharp']:14.2f} {m['blur'] / m['sharp']:11.2f} "
            f"{np.median(blur_px):8.2f} {np.mean(casts):6.2f}"
        )
        print(f"{'':21} mean ratio blur/sharp {mean['blur'] / mean['sharp']:.2f}")


def bench_generate() -> None:
    """Whole sequences (5 s, 101 frames): PNG encoding inline vs on a background thread."""
    from ffinit_core.sim import generate

    tmp = Path(tempfile.mkdtemp())
    times: dict[int, list[float]] = {0: [], 1: []}
    for _ in range(3):
        for workers in (0, 1):
            t0 = time.perf_counter()
            generate({"duration_s": 5.0}, tmp / f"w{workers}", workers=workers)
            times[workers].append(time.perf_counter() - t0)
    m0, m1 = (float(np.median(times[w])) for w in (0, 1))
    print(
        f"generate 5 s TUM-VI room: inline PNG {m0:.2f} s, PNG thread {m1:.2f} s, "
        f"ratio {m0 / m1:.2f}"
    )
    shutil.rmtree(tmp)


def bench_motion() -> None:
    gt = ROOT.parent / "shared" / "data" / "tumvi_gt" / "dataset-room1_512_16.csv"
    if gt.is_file():
        t0 = time.perf_counter()
        replay(gt, 30.0, 30.0)
        print(f"replay fit, 30 s of room1: {(time.perf_counter() - t0) * 1e3:.0f} ms")
    spl = handheld(0, 30.0, get_rig("tumvi").T_I_C[:3, :3])
    t_ns = np.arange(0, 6001, dtype=np.int64) * 5_000_000
    t0 = time.perf_counter()
    synthesize_imu(spl, t_ns, 0, get_rig("tumvi").imu_noise, 0, True, np.zeros(3), np.zeros(3))
    print(f"IMU synthesis, 30 s at 200 Hz: {(time.perf_counter() - t0) * 1e3:.0f} ms")


def bench_room1() -> None:
    from ffinit_core.sim import generate, load_spec

    sample = ROOT / "sample_data" / "room1"
    out = Path(tempfile.mkdtemp()) / "room1"
    t0 = time.perf_counter()
    generate(load_spec(sample / "spec.yaml"), out, base_dir=sample, progress=True)
    print(f"room1 sample (601 frames): {time.perf_counter() - t0:.1f} s")
    shutil.rmtree(out.parent)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--room1", action="store_true", help="also time the room1 sample render")
    ap.add_argument("--only-blur", action="store_true", help="only the blur / sharp ratios")
    args = ap.parse_args()
    bench_blur(args.frames)
    if args.only_blur:
        return
    bench_render(args.frames)
    bench_generate()
    bench_motion()
    if args.room1:
        bench_room1()


if __name__ == "__main__":
    main()
