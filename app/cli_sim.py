"""ffinit-sim: render a synthetic sequence (ASL layout + depth0/) from a spec or a real motion.

    ffinit-sim --spec FILE --out DIR
    ffinit-sim --twin GT.csv --rig tumvi|euroc|d455 --scene room|lowtex|office|printer|...
               [--start S] [--duration S] [--seed N] --out DIR

Twin mode replays a real ground-truth file (TUM-VI mocap, 8 columns, or EuRoC, 17 columns)
in a scene sized around it. Known errors print one line and exit 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from app.cli_common import OneLineParser, launch
from ffinit_core.sim.rigs import RIGS
from ffinit_core.sim.scene import SCENES


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="ffinit-sim", description=__doc__.split("\n")[0])
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--spec", type=Path, help="simulator spec YAML")
    src.add_argument("--twin", type=Path, metavar="GT.csv", help="replay a real trajectory")
    p.add_argument("--out", type=Path, required=True, help="output folder (gets mav0/)")
    p.add_argument("--rig", default="tumvi", choices=RIGS)
    p.add_argument("--scene", default="room", choices=SCENES)
    p.add_argument("--start", type=float, default=0.0, help="twin: start in the file [s]")
    p.add_argument("--duration", type=float, default=10.0, help="twin: length [s]")
    p.add_argument("--seed", type=int, default=0, help="twin: IMU and scene seed")
    p.add_argument("--name", default=None, help="twin: sequence name (default: out folder)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def twin_spec(args: argparse.Namespace) -> dict:
    """The spec of a twin run: the real motion, simulated sensors and scene."""
    return {
        "name": args.name or args.out.name,
        "rig": args.rig,
        "scene": args.scene,
        "duration_s": args.duration,
        "trajectory": {
            "type": "replay",
            "gt_file": str(args.twin.resolve()),
            "start_s": args.start,
        },
        "seeds": {"motion": 0, "imu": args.seed, "scene": args.seed},
    }


def run(args: argparse.Namespace) -> int:
    from ffinit_core.sim import generate, load_spec

    if args.spec is not None:
        spec = load_spec(args.spec)
        base = args.spec.resolve().parent
    else:
        spec, base = twin_spec(args), None
    out = generate(spec, args.out, base_dir=base, progress=not args.quiet)
    print(f"wrote {out / 'mav0'}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return launch("ffinit-sim", _parser, run, argv, on_interrupt="nothing was written under --out")


if __name__ == "__main__":
    sys.exit(main())
