"""ffinit-run: one initialization attempt on a sequence, as a report or one JSON object.

    ffinit-run --seq room1 --t 12.5 [--method ff] [--model vggt] [--seed 0]
               [--K 100 --window 0.5 --keyframes 5 ...] [--set NAME=VALUE] [--json] [--track]
               [--explain [--jobs N]]

A thin shell over one ``InitializerSession.attempt``; every option of the table is a flag
(``--describe`` lists them). The launcher's error boundary: a known problem is one line on
stderr and exit code 2; the attempt's own refusals (obs/lin/nl/cov) are results, printed
with exit code 1. ``--track`` also runs the VIO from a successful attempt over track_window
(10 s from the window start; docs/tracking.md) and reports Traj. ATE and the track's failure;
the exit code is then 0 only for the paper's success (initialized and tracked). ``--explain``
re-runs the attempt with each ingredient replaced by its ideal (ffinit_core.explain) and
prints the table and the verdict (``--json``: under "explanation"); its substituted attempts
run in ``--jobs`` worker processes (default 1: one after another, here; starting the worker
pool costs a one-off command more than it saves, docs/explain.md).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from app.cli_common import OneLineParser, add_option_arguments, launch, option_overrides
from app.result_json import result_to_json
from ffinit_core.errors import ConfigError, FFInitError
from ffinit_core.methods import get_method
from ffinit_core.types import NS_PER_S


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="ffinit-run", description=__doc__.split("\n\n")[0])
    p.add_argument("--seq", help="sample name (room1), real name, or a path")
    p.add_argument("--data-root", type=Path, default=None, help="folder of real sequences")
    p.add_argument("--t", type=float, help="seconds from the first camera frame")
    p.add_argument("--cache", type=Path, default=None, help="prediction cache folder")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object")
    p.add_argument(
        "--track", action="store_true", help="track a success over track_window (Traj. ATE)"
    )
    p.add_argument(
        "--explain",
        action="store_true",
        help="why did it fail? re-run with each ingredient ideal (docs/explain.md)",
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=1,
        help="--explain: worker processes for the substituted attempts (default 1: one after "
        "another in this process; the pool's start-up costs a one-off run more than it saves)",
    )
    add_option_arguments(p)
    return p


def run_attempt(args: argparse.Namespace) -> tuple[dict, object]:
    """Load, check the arguments against the sequence, run the attempt (and with --explain
    its explanation, as ``out["explanation"]``)."""
    from ffinit_core.models.factory import EMULATOR_PROFILES
    from ffinit_core.session import InitializerSession, load_sequence
    from ffinit_core.session_pool import resolve_jobs

    jobs = resolve_jobs(getattr(args, "jobs", None))  # a bad --jobs before any work
    overrides = option_overrides(args)  # bad options, too
    seq = load_sequence(args.seq, args.data_root)
    session = InitializerSession(seq, base=overrides, config_file=args.config, cache_dir=args.cache)
    cfg = session.config()
    if cfg.window.window_s > seq.duration_s:
        raise ConfigError(
            "window", cfg.window.window_s, f"no longer than the sequence ({seq.duration_s:.2f} s)"
        )
    check_time(args.t, session, cfg.window.window_s)
    if cfg.bias == "truth" and (seq.gt is None or seq.gt.biases(seq.t0_ns) is None):
        raise ConfigError("bias", "truth", f"ground-truth biases, which {seq.name} has not")
    if args.cache is None and cfg.model.removeprefix("emulator:") not in EMULATOR_PROFILES:
        raise ConfigError(
            "model", cfg.model, f"an emulator profile ({', '.join(EMULATOR_PROFILES)}) or --cache"
        )
    if get_method(cfg.method).uses_prediction:
        session.model(cfg)  # a model that cannot be built is a one-line error here
    t_new_ns = seq.t0_ns + int(round(args.t * NS_PER_S))
    result = session.attempt(t_new_ns, cfg)
    out = result_to_json(result)
    if getattr(args, "track", False):
        out["track"] = track_json(seq, result, cfg) if result.failure is None else None
    if getattr(args, "explain", False):
        from ffinit_core.explain import explain_attempt

        e = explain_attempt(session, t_new_ns, cfg, original=result, jobs=jobs)
        out["explanation"] = e.to_dict()
    return out, result


def track_json(seq: object, result: object, cfg: object) -> dict:
    """The tracked outcome of a successful attempt as plain JSON (track.evaluate)."""
    from ffinit_core.track.evaluate import track_result

    o = track_result(seq, result, cfg)
    f = o.failure
    return {
        "tracked": o.tracked,
        "failure": None if f is None else f.to_dict(),
        "win_ate_m": o.win_ate_m,
        "traj_ate_m": o.traj_ate_m,
        "traj_ate_deg": o.traj_ate_deg,
        "frames": int(o.result.tracked.sum()),
        "duration_s": o.result.duration_s,
        "ms": o.ms,
    }


def check_time(t_s: float, session: object, window_s: float) -> None:
    """``--t`` must end a full window: from the first full window's frame to the last frame
    (seconds from the first frame); ConfigError naming that range otherwise."""
    seq = session.sequence
    ends = session.attempt_times(window_s)
    t0 = int(seq.frames.t_ns[0])
    if len(ends) == 0:
        raise ConfigError("window", window_s, f"a window shorter than {seq.name}")
    lo = (int(ends[0]) - t0) / NS_PER_S
    hi = (int(ends[-1]) - t0) / NS_PER_S
    half_frame = 0.5 * float(np.median(np.diff(seq.frames.t_ns))) / NS_PER_S if len(ends) > 1 else 0
    if not lo - half_frame <= t_s <= hi + half_frame:
        raise ConfigError(
            "t",
            t_s,
            f"a time in [{lo:.2f}, {hi:.2f}] s of {seq.name} (the first full {window_s:g} s "
            "window .. the last frame)",
        )


def report(out: dict) -> str:
    """Short human-readable report of the --json object."""
    lines = [f"{out['seq']} t={out['t_new']:.3f} s  method={out['method']}  model={out['model']}"]
    if out["success"]:
        lines.append("success")
    else:
        f = out["failure"]
        lines.append(f"FAILED [{f['category']}] {f['reason']}: {f['message']}")
    lin = out["linear"]
    if lin:
        sv = lin["singular_values"]
        speed = sum(v * v for v in lin["velocity_I0"]) ** 0.5
        ratio = lin["inlier_ratio"]
        inl = f"inliers {100 * ratio:.1f} % of " if ratio is not None else "observations "
        cond = f"  cond {sv[0] / sv[-1]:.3g}" if sv and sv[-1] else ""
        lines.append(
            f"linear: scale {lin['scale']:.4f}  |v| {speed:.3f} m/s  {inl}{lin['num_samples']}"
            + cond
        )
    ref = out["refined"]
    if ref:
        lines.append(
            f"refined: scale {ref['scale']:.4f}  {ref['iterations']} iterations"
            f"  residual {ref['mean_residual_px']:.3f} px"
        )
    err = out["errors"]
    for stage in ("linear", "refined"):
        g = err.get(f"gravity_deg_{stage}")
        if g is None:
            continue
        v, s = err.get(f"velocity_mps_{stage}"), err.get(f"scale_pct_{stage}")
        s_txt = f"  scale {s:.2f} %" if s is not None else ""
        lines.append(f"errors {stage}: gravity {g:.3f} deg  velocity {v:.3f} m/s{s_txt}")
    tr = out.get("track")
    if tr is not None:
        f = tr["failure"]
        ate = "–" if tr["traj_ate_m"] is None else f"{tr['traj_ate_m']:.3f} m"
        lines.append(
            f"track: {tr['frames']} frames over {tr['duration_s']:.1f} s  Traj. ATE {ate}"
            f"  Win. ATE {tr['win_ate_m']:.3f} m  "
            + ("ok" if f is None else f"FAILED {f['reason']}: {f['message']}")
        )
    t = out["timing_ms"]
    lines.append("timing ms: " + "  ".join(f"{k} {v:.1f}" for k, v in t.items() if v is not None))
    return "\n".join(lines)


def explanation_report(e: dict) -> str:
    """The explanation's table (its ``to_dict``) as the core prints it."""
    from ffinit_core.explain import explanation_from_dict

    return (
        "why? (each ingredient ideal in turn; docs/explain.md)\n" + explanation_from_dict(e).table()
    )


def run(args: argparse.Namespace) -> int:
    if args.seq is None or args.t is None:
        raise FFInitError("the following arguments are required: --seq, --t")
    out, _ = run_attempt(args)
    if args.json:
        print(json.dumps(out))
    else:
        print(report(out))
        if "explanation" in out:
            print("\n" + explanation_report(out["explanation"]))
    ok = out["success"] and (not args.track or out["track"]["tracked"])
    return 0 if ok else 1


def main(argv: list[str] | None = None) -> int:
    return launch("ffinit-run", build_parser, run, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
