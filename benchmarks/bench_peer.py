"""FF and our Dong-Si against OpenVINS's initializer (ov_init) on the same windows of one
twin: the attempt, and Dong-Si stage by stage.

    python benchmarks/bench_peer.py [--seq twin_V1_02] [--stretches 4] [--stretch 0.5]
           [--rounds 2] [--repeat 2] [--clock cpu|wall] [--ff-bias zero|truth]
           [--peer /tmp/peer_openvins_build/build_peer/ovinit_asl]

The peer is the unmodified OpenVINS dynamic initializer (``ovinit_asl``, README in
shared/peer_openvins; skipped with a message when it is not built) on the twin's rendered
ASL folder (the same images and IMU our code reads), its EuRoC defaults (2 s window, 50 KLT
features). The windows end at every frame of --stretches stretches of --stretch seconds
spread over the twin. Per stretch and round the peer runs over the frames from
PEER_LEAD_S before its first window's start to its last frame (``--start-ns``,
``--end-ns``: its tracker's history), once without attempts and once per configuration
attempting at every window end of the stretch (``--at-file``): ``repro`` =
``--mle-threads 1 --mle-max-time 100`` (Ceres single-threaded, no time limit:
bit-reproducible) and ``default`` (6 MLE threads, 0.05 s limit). An attempt line has
``time_ms`` (the wall time of ``DynamicInitializer::initialize``; tracking is not in it)
and its timers ``prelim`` (window and feature selection, rotation gate), ``linsys_setup``
(preintegration at the chosen poses and the linear system), ``linsys`` (its solve),
``mle_setup``, ``mle`` (Ceres), ``covariance``, and ``track_ms`` (``TrackKLT::
feed_new_camera`` of that frame, decoding not included).

Clocks (``--clock``): ``cpu`` (default; on a machine shared with other jobs wall times move
3-10x with the load) or ``wall``. With ``cpu`` our timers read this process's CPU time; the
peer's CPU comes from the operating system (``getrusage`` of its process tree, forked
attempts included): the CPU of a stretch's attempts is the run with them minus the run
without; an attempt's CPU (and its stages') is its wall timers times that run's attempt CPU
/ attempt wall (its initializer runs single-threaded in ``repro``); its tracking per frame
is the run without attempts minus a run over the last frame alone (reading the data), over
the frames in between (image decoding included, so ours includes decoding then too). With
``wall`` the peer's own timers and ``track_ms`` are used as printed.

Ours, in this process, each attempt run once untimed first, then timed --repeat times
(medians):

* FF at its defaults (0.5 s window), the model's prediction cached: the attempt without the
  prediction (``total - prediction``). Target (issue 28): <= 0.10x the peer's attempt.
  ``--ff-bias truth`` linearizes FF at the twin's true IMU biases (the ``bias`` option):
  with the real V1_02 biases the zero-bias linear solve fails RANSAC in most 0.5 s windows,
  and a failed attempt skips the refinement (the ratio needs windows where both succeed).
* Dong-Si at 2 s, like for like with the peer's stages: ``tracking per frame`` = the
  continuous tracker over the window's frames (``track_frames``, with ``cpu`` plus the
  frames' decoding) / frames; ``linear system`` = the preintegration at the chosen pose times +
  ``dongsi_linear`` (peer: linsys_setup + linsys); ``MLE`` = the feature VI-BA
  (``refine_features``, its default solver gtsam) + the covariance stage (peer: mle_setup +
  mle + covariance); ``MLE, dense solver``: the same call repeated with
  ``solver="dense"`` (the opt-in solver; its result is dropped) + the covariance stage.
  Target: each <= 1.5x the peer's. The functions are timed by wrapping the names the method
  module calls (benchmark-only instrumentation; the attempt's own stage times are printed
  beside them).

Medians over rounds per window, then over the windows where both ran (the FF ratio: where
both succeed; every window is an attempt of both). Rounds alternate peer and ours;
machines and load differ, so only the ratios carry over.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_PEER = Path("/tmp/peer_openvins_build/build_peer/ovinit_asl")
PEER_CONFIGS = {"repro": ["--mle-threads", "1", "--mle-max-time", "100"], "default": []}
#: the peer runs from this long before a window's start (its tracker's history)
PEER_LEAD_S = 1.0
TARGET_FF, TARGET_STAGE = 0.10, 1.5


def run_peer(peer: Path, asl: Path, start_ns: int, end_ns: int, at_ns: list[int],
             extra: list[str]) -> tuple[dict[int, dict], float]:  # fmt: skip
    """({attempt t_ns: the peer's JSON line}, CPU seconds of its process tree, forked
    attempts included) for a run over the frames from start_ns to end_ns attempting at the
    frames at_ns (none: end_ns + 1)."""
    with tempfile.NamedTemporaryFile("w", suffix=".txt", delete=False) as f:
        f.write("\n".join(str(t) for t in (at_ns or [end_ns + 1])))
    cmd = [str(peer), "--dataset", str(asl), "--start-ns", str(start_ns), "--end-ns",
           str(end_ns), "--at-file", f.name, "--quiet", *extra]  # fmt: skip
    try:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        out = subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=3600)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    finally:
        os.unlink(f.name)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    lines = [json.loads(ln) for ln in out.stdout.splitlines() if ln.startswith("{")]
    return {int(ln["t_ns"]): ln for ln in lines}, cpu


class Instrument:
    """Wall time of the calls the Dong-Si method makes, by name (wrapping module attributes
    for the benchmark's process only)."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = defaultdict(float)
        self.frames = 0

    def wrap(self, module, name: str, key: str, count_frames: bool = False) -> None:
        fn = getattr(module, name)

        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            out = fn(*args, **kwargs)
            self.ms[key] += 1e3 * (time.perf_counter() - t0)
            if count_frames:
                self.frames += len(args[1])
            return out

        setattr(module, name, timed)

    def also(self, module, name: str, key: str, **extra) -> None:
        """After each call of module.name, time the same call again with extra keywords
        (its result is dropped: the attempt goes on with the first)."""
        fn = getattr(module, name)

        def timed(*args, **kwargs):
            out = fn(*args, **kwargs)
            kwargs.pop("on_iteration", None)
            t0 = time.perf_counter()
            fn(*args, **kwargs, **extra)
            self.ms[key] += 1e3 * (time.perf_counter() - t0)
            return out

        setattr(module, name, timed)

    def reset(self) -> None:
        self.ms.clear()
        self.frames = 0


def _median(v) -> float:
    v = [x for x in v if x is not None and np.isfinite(x)]
    return statistics.median(v) if v else float("nan")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seq", default="twin_V1_02")
    ap.add_argument("--stretches", type=int, default=4, help="stretches of attempts")
    ap.add_argument("--stretch", type=float, default=0.5, help="s of attempts per stretch")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--peer", type=Path, default=DEFAULT_PEER)
    ap.add_argument("--clock", choices=("cpu", "wall"), default="cpu")
    ap.add_argument("--ff-bias", choices=("zero", "truth"), default="zero",
                    help="FF's IMU bias linearization point (truth: where the twin's real "
                         "biases make the zero-bias linear solve fail, FF's whole attempt "
                         "is still timed)")  # fmt: skip
    args = ap.parse_args(argv)
    if not (args.peer.is_file() and os.access(args.peer, os.X_OK)):
        print(f"bench_peer: skipped, the OpenVINS peer is not built ({args.peer}; "
              "see shared/peer_openvins/README.md)")  # fmt: skip
        return 0
    if args.clock == "cpu":  # every stage timer of ours reads the process's CPU time
        time.perf_counter = time.process_time
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_speed import _Cached

    import app  # noqa: F401 - OpenBLAS threads as the console scripts
    import ffinit_core.sim  # noqa: F401 - registers the sample renderer
    from ffinit_core import types as types_mod
    from ffinit_core.baselines import dongsi as dongsi_mod
    from ffinit_core.features import tracker as tracker_mod
    from ffinit_core.io.catalog import load_sequence, resolve_sequence
    from ffinit_core.methods import base as base_mod
    from ffinit_core.methods import stages as stages_mod
    from ffinit_core.models.factory import make_model
    from ffinit_core.options import InitConfig
    from ffinit_core.pipeline import initialize

    asl = resolve_sequence(args.seq)
    seq = load_sequence(asl)
    t_frames = np.asarray(seq.frames.t_ns, dtype=np.int64)
    cfg_ff = InitConfig.for_dataset(seq.dataset, method="ff", model="vggt")
    cfg_ff = cfg_ff.replace(bias=args.ff_bias)
    cfg_ds = InitConfig.for_dataset(seq.dataset, method="dongsi").replace(window=2.0)
    lead_ns = int((cfg_ds.window.window_s + PEER_LEAD_S) * 1e9)
    starts = np.linspace(seq.t0_ns + lead_ns, int(t_frames[-1]) - int((args.stretch + 0.5) * 1e9),
                         args.stretches).astype(np.int64)  # fmt: skip
    stretches = []  # (first frame time, attempt frame times)
    for t in starts:
        at = t_frames[(t_frames >= t) & (t_frames < t + int(args.stretch * 1e9))]
        stretches.append((int(at[0]), [int(x) for x in at]))
    times = [t for _, at in stretches for t in at]
    model = _Cached(make_model(cfg_ff.model, seq, cfg_ff.seed))
    inst = Instrument()
    inst.wrap(base_mod, "track_frames", "track", count_frames=True)
    inst.wrap(types_mod.CameraFrames, "load_images", "decode")
    inst.wrap(base_mod, "preintegrate_window", "preint")
    inst.wrap(stages_mod, "dongsi_linear", "linear")
    inst.wrap(stages_mod, "refine_features", "ba")
    inst.also(stages_mod, "refine_features", "ba_dense", solver="dense")
    del dongsi_mod, tracker_mod
    peer = {name: defaultdict(list) for name in PEER_CONFIGS}  # t -> JSON lines
    peer_k = {name: defaultdict(list) for name in PEER_CONFIGS}  # t -> CPU / wall of its run
    peer_track = defaultdict(list)  # t -> tracking CPU ms per frame (decoding included)
    ours = defaultdict(lambda: defaultdict(list))
    load = [os.getloadavg()[0]]
    for _ in range(args.rounds):
        for first, at in stretches:
            start, end = first - lead_ns, at[-1]
            _, base = run_peer(args.peer, asl, start, end, [], [])
            _, startup = run_peer(args.peer, asl, end, end, [], [])  # one frame: reading
            frames = int(np.sum((t_frames >= start) & (t_frames <= end)))
            for t in at:
                peer_track[t].append(1e3 * (base - startup) / max(1, frames - 1))
            for name, extra in PEER_CONFIGS.items():
                lines, cpu = run_peer(args.peer, asl, start, end, at, extra)
                wall = sum(float(ln.get("time_ms") or 0.0) for ln in lines.values())
                k = 1e3 * (cpu - base) / wall if wall > 0 else float("nan")
                for t, line in lines.items():
                    peer[name][t].append(line)
                    peer_k[name][t].append(k)
        for t in times:
            initialize(seq, t, cfg_ff, model=model)  # warm: the prediction into the cache
            initialize(seq, t, cfg_ds)
            for _ in range(args.repeat):
                res = initialize(seq, t, cfg_ff, model=model)
                tm = res.timing_ms
                ours[t]["ff"].append(tm["total"] - tm.get("prediction", 0.0))
                ours[t]["ff_ok"].append(bool(res.success))
                inst.reset()
                res = initialize(seq, t, cfg_ds)
                tm, ms = res.timing_ms, dict(inst.ms)
                ours[t]["ds_ok"].append(bool(res.success))
                ours[t]["ds_total"].append(tm["total"])
                if inst.frames and "track" in ms:
                    decode = ms.get("decode", 0.0) if args.clock == "cpu" else 0.0
                    ours[t]["track_pf"].append((ms["track"] + decode) / inst.frames)
                # the linear system: the second preintegration (at the chosen poses) + solve
                if "linear" in ms:
                    ours[t]["linsys"].append(ms["linear"] + ms.get("preint", 0.0))
                if "ba" in ms:
                    ours[t]["mle"].append(ms["ba"] + tm.get("covariance", 0.0))
                if "ba_dense" in ms:
                    ours[t]["mle_dense"].append(ms["ba_dense"] + tm.get("covariance", 0.0))
                for key, v in tm.items():
                    ours[t]["stage:" + key].append(v)
        load.append(os.getloadavg()[0])
    _report(args, times, peer, peer_k, peer_track, ours, load)
    return 0


def _stage(line: dict, *keys: str) -> float | None:
    """Sum of the peer's stage timers (ms) keys, None when one is missing."""
    tm = line.get("timing_ms") or {}
    if not all(tm.get(k) is not None for k in keys):
        return None
    return sum(float(tm[k]) for k in keys)


#: (label, our key, the peer's number of one attempt line (ms, its clock), like for like)
STAGES = (
    ("tracking per frame", "track_pf", None, True),
    ("linear system", "linsys", lambda ln: _stage(ln, "linsys_setup", "linsys"), True),
    ("MLE (+ covariance)", "mle", lambda ln: _stage(ln, "mle_setup", "mle", "covariance"), True),
    (
        "MLE, dense solver",
        "mle_dense",
        lambda ln: _stage(ln, "mle_setup", "mle", "covariance"),
        True,
    ),
    ("Dong-Si attempt", "ds_total", lambda ln: ln.get("time_ms"), False),
)


def _report(args, times, peer, peer_k, peer_track, ours, load) -> None:
    print(f"{args.seq}: {len(times)} windows ({args.stretches} stretches of {args.stretch:g} s, "
          f"every frame), {args.rounds} rounds (peer once, ours "
          f"{args.repeat}x per round), {args.clock} clock, medians in ms; load average "
          f"{min(load):.1f}-{max(load):.1f}")  # fmt: skip
    for name in PEER_CONFIGS:

        def peer_med(t: int, fn, name: str = name) -> float | None:
            """The peer's number fn(line) at window t, median over rounds; with the CPU
            clock scaled by the attempt's CPU / wall (its timers are wall clock)."""
            vals = []
            for line, k in zip(peer[name].get(t, []), peer_k[name].get(t, []), strict=True):
                v = fn(line)
                if v is not None:
                    vals.append(v * (k if args.clock == "cpu" else 1.0))
            return statistics.median(vals) if vals else None

        ok = [t for t in times if peer[name].get(t) and all(ln["success"] for ln in peer[name][t])]
        reasons = Counter(re.sub(r"[-+0-9.e]{3,}", "#", ln["reason"].split(":")[-1]).strip()[:60]
                          for t in times
                          for ln in peer[name].get(t, []) if not ln["success"])  # fmt: skip
        print(
            f"\npeer '{name}' ({' '.join(PEER_CONFIGS[name]) or 'EuRoC config'}): "
            f"{len(ok)}/{len(times)} windows succeed; failures: {dict(reasons) or 'none'}"
        )
        ff = [(_median(ours[t]["ff"]), peer_med(t, lambda ln: ln.get("time_ms")))
              for t in ok if all(ours[t]["ff_ok"])]  # fmt: skip
        ff = [(a, b) for a, b in ff if b]
        if ff:
            a, b = _median([x for x, _ in ff]), _median([y for _, y in ff])
            verdict = "holds" if a / b <= TARGET_FF else "MISSED"
            print(
                f"  FF attempt - prediction {a:8.2f}  vs peer attempt {b:8.2f}:  ratio "
                f"{a / b:.3f} (target <= {TARGET_FF:.2f}: {verdict}; {len(ff)} windows)"
            )
        else:
            print("  FF attempt - prediction: no window where both succeed (FF bias "
                  f"{args.ff_bias}; see the successes below)")  # fmt: skip
        print(f"  {'Dong-Si at 2 s, stage':<22}{'ours':>10}{'peer':>10}{'ours/peer':>11}")
        for label, key, fn, like in STAGES:
            if fn is None:  # tracking: the peer's per-frame number

                def track(t: int, name: str = name) -> float | None:
                    if args.clock == "cpu":
                        return _median(peer_track[t])
                    got = [ln["track_ms"] for ln in peer[name].get(t, []) if ln.get("track_ms")]
                    return statistics.median(got) if got else None

                pairs = [(_median(ours[t][key]), track(t)) for t in times]
            else:
                pairs = [(_median(ours[t][key]), peer_med(t, fn)) for t in times]
            pairs = [(a, b) for a, b in pairs if np.isfinite(a) and b]
            if not pairs:
                print(f"  {label:<22}{'-':>10}{'-':>10}")
                continue
            a, b = _median([x for x, _ in pairs]), _median([y for _, y in pairs])
            if like:
                note = f"(target <= {TARGET_STAGE:g}: "
                note += ("holds" if a / b <= TARGET_STAGE else "MISSED") + ")"
            else:
                note = "(not like for like: the peer's excludes tracking)"
            print(f"  {label:<22}{a:>10.2f}{b:>10.2f}{a / b:>11.2f}  {note}")
    print("\nours, Dong-Si at 2 s, the attempt's own stage times (medians):")
    keys = sorted({k for t in times for k in ours[t] if k.startswith("stage:")})
    print("  " + ", ".join(f"{k[6:]} {_median([_median(ours[t][k]) for t in times]):.1f}"
                           for k in keys))  # fmt: skip
    ds_ok = sum(all(ours[t]["ds_ok"]) for t in times)
    ff_ok = sum(all(ours[t]["ff_ok"]) for t in times)
    print(f"  Dong-Si successes {ds_ok}/{len(times)}; FF successes {ff_ok}/{len(times)}")


if __name__ == "__main__":
    sys.exit(main())
