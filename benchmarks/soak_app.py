"""The long soak of the debugger: random changes through the running panel and worker.

    python benchmarks/soak_app.py [--changes 500] [--seed 18]
    python benchmarks/soak_app.py --walk --minutes 45 --changes 100000   # issue 30's walk
    python benchmarks/soak_app.py --walk --minutes 15 --changes 100000 --project 45

Window jumps and option changes on room1 with the sequence overview running between requests
(tests/test_app_soak.py ``random_soak``; CI runs 80 changes). ``--walk`` adds method switches
(every registered method) and the track toggle (the VIO from each success over
``WALK_TRACK_S``), where issue 30 saw the memory step up. Prints the request counts, the RSS
curve (MB after gc, every 25 changes after a 20-change warm-up), the RSS after each method
switch / track toggle, the request latency median and p95 (submit to applied, ms) and the
wall time; with ``--project M``, the least-squares slope of RSS against the wall time over
the second half of the samples (after the caches have filled) and the RSS it projects at
M minutes: a projection, not a measurement. The Rerun server process is not part of this
process (its memory is capped by ``--server-memory-limit``, app/cli_viz.py). Latency
depends on the machine and its load: compare runs of one machine, in one sitting.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def main() -> int:
    import numpy as np
    from test_app_soak import RANDOM_OPTIONS, WALK_OPTIONS, WALK_TRACK_S, random_soak

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--changes", type=int, default=500)
    ap.add_argument("--seed", type=int, default=18)
    ap.add_argument("--walk", action="store_true", help="method switches and tracking too")
    ap.add_argument("--minutes", type=float, default=None, help="stop after this long")
    ap.add_argument(
        "--project",
        type=float,
        default=None,
        metavar="M",
        help="project the RSS at M minutes from the slope of the second half",
    )
    args = ap.parse_args()
    options = WALK_OPTIONS if args.walk else RANDOM_OPTIONS
    base = {"track_window": WALK_TRACK_S} if args.walk else None
    out = random_soak(args.changes, seed=args.seed, options=options, base=base,
                      minutes=args.minutes)  # fmt: skip
    lat = np.asarray(out["latencies_ms"], dtype=float)
    print(f"{out['changes']} changes (seed {args.seed}{', walk' if args.walk else ''}) "
          f"in {out['wall_s']:.0f} s")  # fmt: skip
    print(f"requests: {out['submitted']} submitted, {out['ran']} ran, {out['dropped']} dropped "
          f"as stale; errors: {len(out['errors'])}")  # fmt: skip
    for e in out["errors"][:5]:
        print("  ", e.splitlines()[-1])
    print(f"overview windows done (largest count seen): {out['overview_done']}")
    print(f"RSS MB at start {out['rss_start_mb']:.0f}; after n changes (post warm-up):")
    print("  " + ", ".join(f"{k}: {mb:.0f}" for k, mb in out["curve"]))
    if len(out["curve"]) > 1:
        growth = out["curve"][-1][1] - out["curve"][0][1]
        print(f"  growth {growth:+.0f} MB over {out['curve'][-1][0] - out['curve'][0][0]} changes")
    if out["curve_s"]:
        print("RSS MB against the wall time (min: MB):")
        print("  " + ", ".join(f"{t / 60:.1f}: {mb:.0f}" for t, mb in out["curve_s"]))
        print(f"  peak of the samples {max(mb for _, mb in out['curve_s']):.0f} MB")
    if args.project is not None and len(out["curve_s"]) >= 4:
        half = np.asarray(out["curve_s"][len(out["curve_s"]) // 2 :], dtype=float)
        slope, icept = np.polyfit(half[:, 0] / 60.0, half[:, 1], 1)
        print(f"  slope over {half[0, 0] / 60:.1f}-{half[-1, 0] / 60:.1f} min: "
              f"{slope:+.1f} MB/min; projected at {args.project:.0f} min: "
              f"{icept + slope * args.project:.0f} MB (a projection)")  # fmt: skip
    if out["by_kind"]:
        print("RSS MB after each method switch / track toggle:")
        print("  " + ", ".join(f"{k} {mb:.0f}" for k, mb in out["by_kind"]))
    if lat.size:
        print(f"latency ms over {lat.size} applied requests: median {np.median(lat):.0f}, "
              f"p95 {np.percentile(lat, 95):.0f}, max {lat.max():.0f}")  # fmt: skip
    ok = not out["errors"] and out["ran"] + out["dropped"] == out["submitted"]
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
