"""The baselines' feature VI-BA by its two solvers on many windows: same decisions, same
optimum? (As compare_solvers.py for FF.)

    python benchmarks/compare_feature_ba.py [--seqs twin_V1_02,twin_room1]
           [--methods dongsi,dep_ab,dep_const,lc] [--windows 25] [--window-s S]

For every method and window the attempt runs once (its own tracks, linear stage and
inputs); its ``refine_features`` call is then repeated with ``solver="gtsam"`` (gtsam's
LevenbergMarquardtOptimizer, the reference) and ``solver="dense"`` (baselines/
feature_problem.py). Counted per method: windows whose outcome (success / failure reason)
differs, whose iteration count or kept tracks differ, and the largest relative difference
of the refined estimates (g_I0, v_I0, biases, keyframe positions) where both succeed.
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict

import numpy as np


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seqs", default="twin_V1_02,twin_room1")
    ap.add_argument("--methods", default="dongsi,dep_ab,dep_const,lc")
    ap.add_argument("--windows", type=int, default=25)
    ap.add_argument("--window-s", type=float, default=None, help="window length (defaults)")
    args = ap.parse_args(argv)
    import app  # noqa: F401 - OpenBLAS threads as the console scripts
    import ffinit_core.sim  # noqa: F401 - registers the sample renderer
    from ffinit_core.baselines import feature_ba
    from ffinit_core.io.catalog import load_sequence
    from ffinit_core.methods import stages
    from ffinit_core.options import InitConfig
    from ffinit_core.pipeline import initialize

    calls: dict[str, list] = defaultdict(list)

    def spy(*a, **k):  # the methods' feature VI-BA: stages.feature_refinement's call
        k.pop("on_iteration", None)
        calls[a[0]].append((a, k))  # a[0]: the method's name
        return feature_ba.refine_features(*a, **k)

    stages.refine_features = spy
    rows = defaultdict(lambda: defaultdict(list))
    for seq_name in args.seqs.split(","):
        seq = load_sequence(seq_name)
        t = np.asarray(seq.frames.t_ns, dtype=np.int64)
        ends = np.linspace(seq.t0_ns + 3e9, t[-1] - 0.5e9, args.windows).astype(np.int64)
        for method in args.methods.split(","):
            cfg = InitConfig.for_dataset(seq.dataset, method=method, model="vggt")
            if args.window_s:
                cfg = cfg.replace(window=args.window_s)
            for t_end in ends:
                calls[method].clear()
                initialize(seq, int(t[np.searchsorted(t, t_end)]), cfg)
                for a, k in calls[method]:
                    ref = feature_ba.refine_features(*a, **k, solver="gtsam")
                    new = feature_ba.refine_features(*a, **k, solver="dense")
                    _compare(rows[method], ref, new, feature_ba.FeatureBA)
            print(f"  {seq_name} {method}: {len(rows[method]['outcome'])} calls so far",
                  flush=True)  # fmt: skip
    print(f"\n{args.seqs}, {args.windows} windows each, model vggt: dense vs gtsam "
          "(the reference)")  # fmt: skip
    print(f"  {'method':<10}{'calls':>7}{'outcome':>9}{'iter.':>7}{'kept':>6}"
          f"{'max rel diff':>14}{'median':>10}")  # fmt: skip
    for method, r in rows.items():
        d = [x for x in r["diff"] if np.isfinite(x)]
        print(f"  {method:<10}{len(r['outcome']):>7}{sum(r['outcome']):>9}{sum(r['iter']):>7}"
              f"{sum(r['kept']):>6}{max(d, default=float('nan')):>14.2e}"
              f"{float(np.median(d)) if d else float('nan'):>10.2e}")  # fmt: skip
    print(
        "  (outcome / iter. / kept: calls whose outcome, iteration count or kept tracks "
        "differ; rel diff over calls where both succeed)"
    )
    return 0


def _compare(acc, ref, new, FeatureBA) -> None:
    ok_r, ok_n = isinstance(ref, FeatureBA), isinstance(new, FeatureBA)
    acc["outcome"].append(ok_r != ok_n or (not ok_r and ref.reason != new.reason))
    if not (ok_r and ok_n):
        return
    a, b = new.refined, ref.refined
    acc["iter"].append(a.iterations != b.iterations)
    acc["kept"].append(not np.array_equal(new.kept, ref.kept))
    worst = 0.0
    for name in ("g_I0", "v_I0", "b_g", "b_a", "p_G_Ii"):
        x, y = np.asarray(getattr(a, name), float), np.asarray(getattr(b, name), float)
        worst = max(worst, float(np.max(np.abs(x - y) / np.maximum(np.abs(y), 1e-3))))
    acc["diff"].append(worst)


if __name__ == "__main__":
    sys.exit(main())
