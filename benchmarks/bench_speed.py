"""Old code vs new code on the same windows, in one run: per-stage medians and ratios.

    python benchmarks/bench_speed.py --against pre-arch [--seq room1] [--windows 15]
           [--methods ff,sc,dongsi] [--rounds 3] [--model vggt] [--clock wall|cpu]
           [--prediction model|cached]

Checks REV out in a temporary git worktree and starts one worker process on each tree (the
old one with PYTHONPATH at the worktree). The driver then asks both for the same attempts in
alternation (old, new, new, old, ...: drift of a loaded machine falls on both), each worker
running ``initialize`` on its own code with its model built once and the keyframe images of
the window already decoded (the attempt is run once untimed first). It prints the median of
every timing key per method, old and new, the ratio new / old, the attempt without the
model's prediction ("attempt - prediction") and the refinement with its covariance ("refine +
covariance"), then the ratios the targets of DESIGN.md §10 / issue 16 name, with the target
and whether it holds. Machines differ ~3x: only the ratio carries over.

--clock cpu times every stage in process CPU time (robust on a machine shared with other
jobs, where the wall clock also counts waiting for a core); --prediction cached hands each
window's prediction back from the untimed warm-up attempt (what a prediction cache gives:
"the attempt without the prediction" then really runs without it, image decoding included
only where the code still does it). An old commit whose renderer differs renders the sample
once in its worktree; that render is kept in $TMPDIR/ffinit-bench-renders/<sha> for the next
run against the same commit.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------- worker (either tree)
def _worker(seq_name: str, model_name: str, clock: str, prediction: str) -> None:
    """Answer {"method", "t_ns"} lines with {"timing_ms", "success", "reason"} lines.

    clock "cpu": every stage timer reads the process's CPU time (all threads) instead of
    the wall clock (``time.perf_counter`` is replaced before the code is imported): on a
    machine shared with other jobs the wall clock also counts the time spent waiting for a
    core. prediction "cached": the model predicts each window once (the warm-up attempt)
    and hands that prediction back afterwards, as a prediction cache would.
    """
    if clock == "cpu":
        import time

        time.perf_counter = time.process_time

    # Only this tree's code: an editable install's finder would otherwise supply modules that
    # exist in the installed tree but not in this one (and mix the two versions).
    def editable(finder: object) -> bool:
        return "editable" in getattr(finder, "__name__", type(finder).__name__).lower()

    sys.meta_path[:] = [f for f in sys.meta_path if not editable(f)]
    import ffinit_core.sim  # noqa: F401 - registers the sample renderer (new code)

    try:
        from ffinit_core.pipeline import initialize
    except ImportError:  # the code before the architecture change
        from ffinit_core.init.pipeline import initialize
    try:
        from ffinit_core.options import InitConfig
    except ImportError:
        from ffinit_core.init.config import InitConfig
    from ffinit_core.io.catalog import load_sequence
    from ffinit_core.models.factory import make_model

    seq = load_sequence(seq_name)
    models: dict[str, object] = {}
    print(json.dumps({"ready": True, "t_ns": [int(t) for t in seq.frames.t_ns]}), flush=True)
    for line in sys.stdin:
        req = json.loads(line)
        cfg = InitConfig.for_dataset(seq.dataset, method=req["method"], model=model_name)
        if model_name not in models:
            models[model_name] = make_model(cfg.model, seq, cfg.seed)
            if prediction == "cached":
                models[model_name] = _Cached(models[model_name])
        model = models[model_name]
        if req.get("warm"):
            initialize(seq, int(req["t_ns"]), cfg, model=model)
        res = initialize(seq, int(req["t_ns"]), cfg, model=model)
        reason = "" if res.failure is None else res.failure.reason
        out = {"timing_ms": res.timing_ms, "success": bool(res.success), "reason": reason}
        print(json.dumps(out), flush=True)


class _Cached:
    """A model that predicts each window (its keyframe times) once."""

    def __init__(self, model: object):
        self.model, self.name, self._memo = model, model.name, {}

    def key(self) -> str:
        return self.model.key()

    def recall(self, camera, t_ns):
        """The prediction without images when it is held (code that asks: since issue 16)."""
        return self._memo.get(tuple(int(t) for t in t_ns))

    def predict(self, images, camera, t_ns):
        key = tuple(int(t) for t in t_ns)
        if key not in self._memo:
            self._memo = {key: self.model.predict(images, camera, t_ns)}  # the last window
        return self._memo[key]


# ---------------------------------------------------------------------- driver
class JsonWorker:
    """A worker process spoken to in JSON lines: one request a line on its stdin, one answer
    a line on its stdout (bench_units.py's worker speaks the same)."""

    proc: subprocess.Popen
    close_timeout_s = 30

    def ask(self, **req) -> dict:
        self.proc.stdin.write(json.dumps(req) + "\n")
        self.proc.stdin.flush()
        return json.loads(self.proc.stdout.readline())

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(timeout=self.close_timeout_s)


class Worker(JsonWorker):
    """One worker process on tree; env: variables to set (value None: to unset) on top of
    this process's environment."""

    def __init__(self, tree: Path, seq: str, model: str, clock: str, prediction: str,
                 env: dict[str, str | None] | None = None):  # fmt: skip
        env = {**os.environ, "PYTHONPATH": str(tree), **(env or {})}
        env = {k: v for k, v in env.items() if v is not None}
        cmd = [sys.executable, str(ROOT / "benchmarks" / "bench_speed.py"), "--worker",
               "--seq", seq, "--model", model, "--clock", clock,
               "--prediction", prediction]  # fmt: skip
        self.proc = subprocess.Popen(
            cmd, cwd=tree, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        self.t_ns = json.loads(self.proc.stdout.readline())["t_ns"]


def _renders_cache(rev: str) -> Path:
    """Where the old tree's own renders are kept between runs (per commit)."""
    sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", rev], check=True,
                         capture_output=True, text=True).stdout.strip()  # fmt: skip
    return Path(tempfile.gettempdir()) / "ffinit-bench-renders" / sha


def _link_renders(tree: Path, kept: Path) -> None:
    """Give the worktree rendered samples: the ones an earlier run of the same commit made
    (kept), else this tree's (the renderer re-renders them if the old code's spec hash
    differs, atomically, without touching this tree's copy)."""
    for render in (ROOT / "sample_data").glob("*/render"):
        target = tree / "sample_data" / render.parent.name / "render"
        own = kept / render.parent.name
        if target.parent.is_dir() and not target.exists():
            target.symlink_to(own if own.is_dir() else render, target_is_directory=True)


def _keep_renders(tree: Path, kept: Path) -> None:
    """Move the renders the old code made itself (real folders) to kept for the next run."""
    for render in (tree / "sample_data").glob("*/render"):
        if render.is_dir() and not render.is_symlink():
            dest = kept / render.parent.name
            if not dest.exists():
                dest.parent.mkdir(parents=True, exist_ok=True)
                shutil.move(str(render), str(dest))


@contextlib.contextmanager
def old_tree(rev: str, prefix: str = "ffinit-bench-") -> Iterator[Path]:
    """REV checked out in a temporary git worktree (``<tmp>/old``) with rendered samples
    linked in (_link_renders) and ``<tmp>/shared`` the project's shared data (the twins'
    specs read ground truth there, relative to their folder); on exit the renders it made
    are kept for the next run of the same commit and the worktree is removed. The
    benchmarks' ``--against REV`` use it."""
    tree = Path(tempfile.mkdtemp(prefix=prefix)) / "old"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(tree), rev],
                   check=True)  # fmt: skip
    kept = _renders_cache(rev)
    shared = ROOT.parent / "shared"  # the samples' specs name ../../../shared/data files
    if shared.is_dir():
        (tree.parent / "shared").symlink_to(shared, target_is_directory=True)
    try:
        _link_renders(tree, kept)
        yield tree
    finally:
        _keep_renders(tree, kept)
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)],
                       check=False)  # fmt: skip


def _median(v: list[float]) -> float:
    return statistics.median(v) if v else float("nan")


DERIVED = ("refine + covariance", "attempt - prediction")

#: (method, timing key, target of new / old): issue 16 and DESIGN.md §10
TARGETS = (
    ("ff", "refine + covariance", 0.25),
    ("ff", "attempt - prediction", 0.33),
    ("sc", "attempt - prediction", 1.0),
    ("dongsi", "attempt - prediction", 1.0),
    ("sc", "total", 1.0),
    ("dongsi", "total", 1.0),
)


def derived_timings(tm: dict) -> dict[str, float]:
    """The sums the targets are stated in, from one attempt's timing_ms."""
    out = {"attempt - prediction": float(tm["total"]) - float(tm.get("prediction", 0.0))}
    if "refine" in tm:
        out["refine + covariance"] = float(tm["refine"]) + float(tm.get("covariance", 0.0))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--against", help="git revision of the old code (tag, commit)")
    ap.add_argument("--seq", default="room1")
    ap.add_argument("--model", default="vggt")
    ap.add_argument("--methods", default="ff,sc,dongsi")
    ap.add_argument("--windows", type=int, default=15)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument(
        "--clock",
        choices=("wall", "cpu"),
        default="wall",
        help="stage timers: wall clock, or the process's CPU time (loaded machine)",
    )
    ap.add_argument("--prediction", choices=("model", "cached"), default="model",
                    help="cached: each window's prediction made once (untimed warm-up), as "
                    "with a prediction cache")  # fmt: skip
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        _worker(args.seq, args.model, args.clock, args.prediction)
        return 0
    if not args.against:
        ap.error("--against REV is required")
    methods = [m for m in args.methods.split(",") if m]
    with old_tree(args.against) as tree:
        setup = (args.seq, args.model, args.clock, args.prediction)
        old, new = Worker(tree, *setup), Worker(ROOT, *setup)
        t_all = new.t_ns
        step = max(1, (len(t_all) - 20) // args.windows)
        times = t_all[20::step][: args.windows]  # past the first full window
        timing = {w: {m: defaultdict(list) for m in methods} for w in ("old", "new")}
        ok = {w: defaultdict(int) for w in ("old", "new")}
        for r in range(args.rounds):
            for k, t in enumerate(times):
                for m in methods:
                    order = [("old", old), ("new", new)]
                    if (r + k) % 2:
                        order.reverse()
                    for name, worker in order:
                        out = worker.ask(method=m, t_ns=int(t), warm=True)
                        ok[name][m] += int(out["success"]) if r == 0 else 0
                        tm = out["timing_ms"]
                        for key, v in tm.items():
                            timing[name][m][key].append(float(v))
                        for key, v in derived_timings(tm).items():
                            timing[name][m][key].append(v)
        old.close()
        new.close()
    print(f"{args.seq}, model {args.model}: {len(times)} windows x {args.rounds} rounds, "
          f"old = {args.against}, new = working tree; medians in ms ({args.clock} clock, "
          f"prediction: {args.prediction})")  # fmt: skip
    for m in methods:
        keys = sorted(set(timing["old"][m]) | set(timing["new"][m]),
                      key=lambda k: (k in ("total",) + DERIVED, k))  # fmt: skip
        print(f"\n{m}: successes old {ok['old'][m]}/{len(times)}, new {ok['new'][m]}/{len(times)}")
        print(f"  {'stage':<22}{'old':>10}{'new':>10}{'new/old':>10}")
        for key in keys:
            a, b = _median(timing["old"][m][key]), _median(timing["new"][m][key])
            print(f"  {key:<22}{a:>10.2f}{b:>10.2f}{b / a if a else float('nan'):>10.2f}")
    print("\ntargets (new / old, medians over the same attempts):")
    for m, key, target in TARGETS:
        if m not in methods:
            continue
        a, b = _median(timing["old"][m][key]), _median(timing["new"][m][key])
        ratio = b / a if a else float("nan")
        verdict = "holds" if ratio <= target else "MISSED"
        print(f"  {m:<7}{key:<22}{ratio:>6.2f}  (target <= {target:.2f}: {verdict})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
