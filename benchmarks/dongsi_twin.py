"""Dong-Si on the 15 windows of issue 13's V1_02 twin, beside OpenVINS's ov_init numbers.

The twin (issue 13, docs/baselines.md): the EuRoC V1_02 ground-truth motion replayed in the
simulated room with the EuRoC rig,

    ffinit-sim --twin ../shared/data/euroc_gt/V1_02_medium.csv --rig euroc --scene room \\
        --start 5 --duration 20 --seed 3 --out twin_v102

and 15 windows ending at 2.6, 3.8, ..., 19.4 s. OpenVINS's dynamic initializer on it (the
issue's measurement): 14/15 at 2 s (gravity median 0.40 deg), 0/15 at 0.5 s.

    python benchmarks/dongsi_twin.py --seq twin_v102 [--windows 2 0.5] [--set NAME=VALUE ...]
    python benchmarks/dongsi_twin.py --seq twin_V1_02 --offset 4   # the shipped sample (blur on)

The shipped ``twin_V1_02`` sample replays the same motion from 1 s of the file (image
formation on: exposure, motion blur, noise): ``--offset 4`` puts the windows on the same
motion as the issue's twin (which starts at 5 s).

Prints one line per window (success, linear / refined gravity error, refined velocity error,
features, poses, mean residual, failure) and the success count with the refined gravity
median. Options of the table (``--set tracker_features=200``) apply to every attempt.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

OPENVINS = {2.0: (14, 0.40), 0.5: (0, None)}  # successes of 15, gravity median deg
TIMES_S = np.round(2.0 + (np.arange(15) + 0.5) * 18.0 / 15.0, 2)  # 2.6 .. 19.4


def run(seq: str, window_s: float, overrides: dict, offset_s: float = 0.0) -> list:
    from ffinit_core.session import open_session

    session = open_session(seq, base={"method": "dongsi", "window": window_s, **overrides})
    rows = []
    for t in TIMES_S + offset_s:
        r = session.attempt(session.sequence.t0_ns + int(round(t * 1e9)))
        e, li, f = r.errors, r.linear_info, r.failure

        def fmt(k: str, e: dict = e) -> str:
            return f"{e[k]:.3f}" if e.get(k) is not None else "  -  "

        px = getattr(r.refined, "mean_residual_px", float("nan"))
        why = "" if f is None else f"{f.reason}: {f.message}"
        print(f"  t={t:5.2f} {'ok  ' if r.success else 'FAIL'} gravity "
              f"{fmt('gravity_deg_linear')} / {fmt('gravity_deg_refined')} deg, velocity "
              f"{fmt('velocity_mps_refined')} m/s, features {li.get('num_samples')}, "
              f"poses {li.get('num_poses')}, residual {px:.2f} px {why}", flush=True)  # fmt: skip
        rows.append(r)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seq", required=True, help="the twin (folder or name)")
    ap.add_argument("--windows", type=float, nargs="+", default=[2.0, 0.5])
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--offset", type=float, default=0.0, help="shift of the windows [s]")
    args = ap.parse_args(argv)
    from ffinit_core.options import parse_assignment

    overrides = dict(parse_assignment(a) for a in args.set)
    for L in args.windows:
        print(f"window {L:g} s:")
        rows = run(args.seq, L, overrides, args.offset)
        g = [r.errors["gravity_deg_refined"] for r in rows if r.success]
        med = f"{np.median(g):.2f}" if g else "-"
        ov_n, ov_g = OPENVINS.get(L, (None, None))
        ref = (
            f"OpenVINS {ov_n}/15" + (f", {ov_g:.2f} deg" if ov_g else "")
            if ov_n is not None
            else ""
        )
        print(f"  Dong-Si {len(g)}/15 succeed, refined gravity median {med} deg   ({ref})\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
