"""The FF refinement's two solvers on every window of a sequence: same decisions, same optimum.

    python benchmarks/compare_solvers.py [--seq room1] [--model vggt] [--limit N] [--out F.json]

Runs the FF attempt at every attempt time of the sequence (window.attempt_times: 591 on
room1 at 0.5 s) twice, with the same prediction (the model runs once per window):
``refine_ff(solver="dense")`` (init/dense_lm.py, the default) and ``solver="gtsam"``
(gtsam's LevenbergMarquardtOptimizer on the factor graph, the reference). It counts windows
whose outcome (success, failure reason) differs and prints the largest relative difference
of the refined estimates (g_I0, v_I0, scales, biases, per window: |a - b| / max(|b|, 1e-3),
the largest entry) over windows that reached the refinement with both, and of the iteration
counts. Prints a table; --out writes the per-window rows as JSON (atomic).
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
from collections import Counter

import numpy as np


class _SharedPrediction:
    """The model's prediction made once per window and handed to both runs (t_ns keyed)."""

    def __init__(self, model):
        self.model, self.name, self._last = model, model.name, None

    def key(self) -> str:
        return self.model.key()

    def predict(self, images, camera, t_ns):
        key = tuple(int(t) for t in t_ns)
        if self._last is None or self._last[0] != key:
            self._last = (key, self.model.predict(images, camera, t_ns))
        return self._last[1]


def _estimates(res) -> np.ndarray | None:
    r = res.refined
    if r is None:
        return None
    return np.concatenate([r.g_I0, r.v_I0, np.ravel(r.scales), r.b_g, r.b_a])


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-3)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seq", default="room1")
    ap.add_argument("--model", default="vggt")
    ap.add_argument("--limit", type=int, default=0, help="first N windows only (0: all)")
    ap.add_argument("--out", help="per-window rows as JSON")
    args = ap.parse_args()

    import ffinit_core.methods.ff as ff_method
    from ffinit_core.init.refine_ff import refine_ff
    from ffinit_core.init.window import attempt_times
    from ffinit_core.models.factory import make_model
    from ffinit_core.options import InitConfig
    from ffinit_core.pipeline import initialize
    from ffinit_core.session import load_sequence  # renders shipped samples on demand

    seq = load_sequence(args.seq)
    cfg = InitConfig.for_dataset(seq.dataset, method="ff", model=args.model)
    model = _SharedPrediction(make_model(cfg.model, seq, cfg.seed))
    times = attempt_times(seq.frames.t_ns, cfg.window.window_s)
    if args.limit:
        times = times[: args.limit]
    rows, outcomes = [], Counter()
    for t in times:
        out = {}
        for solver in ("dense", "gtsam"):
            ff_method.refine_ff = functools.partial(refine_ff, solver=solver)
            try:
                res = initialize(seq, int(t), cfg, model=model)
            finally:
                ff_method.refine_ff = refine_ff
            reason = "" if res.failure is None else res.failure.reason
            iters = None if res.refined is None else int(res.refined.iterations)
            out[solver] = (bool(res.success), reason, _estimates(res), iters)
        (ok_d, why_d, x_d, it_d), (ok_g, why_g, x_g, it_g) = out["dense"], out["gtsam"]
        same = ok_d == ok_g and why_d == why_g
        rel = _rel(x_d, x_g) if x_d is not None and x_g is not None else None
        outcomes["same" if same else "differ"] += 1
        rows.append({
            "t_ns": int(t), "dense": [ok_d, why_d, it_d], "gtsam": [ok_g, why_g, it_g],
            "same_decision": same, "max_rel_diff": rel,
        })  # fmt: skip
    rels = [r["max_rel_diff"] for r in rows if r["max_rel_diff"] is not None]
    iters_differ = sum(1 for r in rows if r["dense"][2] != r["gtsam"][2])
    succ = Counter(r["dense"][0] for r in rows)
    print(f"{args.seq}, model {args.model}: {len(rows)} windows (FF, dense vs gtsam solver)")
    print(f"  same decision (success and failure reason): {outcomes['same']}/{len(rows)}")
    print(f"  dense successes {succ[True]}/{len(rows)}")
    if rels:
        print(f"  refined estimates, {len(rels)} windows: max relative difference "
              f"{max(rels):.2e}, median {float(np.median(rels)):.2e}")  # fmt: skip
    print(f"  windows whose iteration counts differ: {iters_differ}")
    for r in rows:
        if not r["same_decision"]:
            print(f"  differs at t_ns={r['t_ns']}: dense {r['dense']}, gtsam {r['gtsam']}")
    if args.out:
        from ffinit_core.io.atomic import write_text_atomic

        write_text_atomic(args.out, json.dumps(rows, indent=1))
    return 0 if outcomes["differ"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
