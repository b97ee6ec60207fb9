"""The long soak of the debugger: 500 random changes through the running panel and worker.

    python benchmarks/soak_app.py [changes, default 500] [seed, default 18]

Window jumps and option changes on room1 with the sequence overview running between requests
(tests/test_app_soak.py ``random_soak``; CI runs 80 changes). Prints the request counts, the
RSS curve (MB after gc, every 25 changes after a 20-change warm-up), the request latency
median and p95 (submit to applied, ms) and the wall time. Latency depends on the machine and
its load: compare runs of one machine, in one sitting.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def main() -> int:
    import numpy as np
    from test_app_soak import random_soak

    n = int(sys.argv[1]) if len(sys.argv) > 1 else 500
    seed = int(sys.argv[2]) if len(sys.argv) > 2 else 18
    out = random_soak(n, seed=seed)
    lat = np.asarray(out["latencies_ms"], dtype=float)
    print(f"{n} changes (seed {seed}) in {out['wall_s']:.0f} s")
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
    print(f"latency ms over {lat.size} applied requests: median {np.median(lat):.0f}, "
          f"p95 {np.percentile(lat, 95):.0f}, max {lat.max():.0f}")  # fmt: skip
    ok = not out["errors"] and out["ran"] + out["dropped"] == out["submitted"]
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
