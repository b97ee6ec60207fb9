"""``ffinit-predict``: fill a prediction cache with a model, for every window the protocol asks.

Run it where the model runs (a GPU machine with torch and the weights); review anywhere with
``ffinit-run / ffinit-viz / ffinit-eval --cache DIR`` (no torch needed there)::

    ffinit-predict --seq room1 --model da3 --out cache/ [--weights PATH] [--device auto]
    ffinit-predict --seq room1 --model emulator:vggt --out cache/      # no torch, for tests
    ffinit-predict --seq MH_01_easy --model vggt --out /shared/cache --engine ray \\
        --ray-address auto --gpus-per-worker 1                            # docs/cluster.md

Windows: every camera frame the evaluation protocol attempts (``--segment 10``: each 10 s
segment from its start + L; ``--segment 0``: every frame from the first + L), or the window
ends of ``--t-list`` (seconds from the first frame). A window the excitation gate refuses
needs no prediction and is skipped. Resumable: valid entries are kept, bad ones redone.
With ``--engine ray`` model actors (one model each, on its own GPU when there are GPUs) take
the windows from a queue; entries are written atomically under names derived from their key,
so several writers on one shared cache folder are safe.
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
import time
from contextlib import closing
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from app.cli_common import (
    OneLineParser,
    add_engine_arguments,
    add_option_arguments,
    launch,
    make_engine,
    option_overrides,
)
from ffinit_core.errors import ConfigError


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog="ffinit-predict",
        description="Run a point-map model over the windows of a sequence; write the cache.",
    )
    p.add_argument("--seq", help="sample name (room1), real name, or a path")
    p.add_argument("--data-root", type=Path, help="folder holding real EuRoC / TUM-VI sequences")
    p.add_argument("--out", type=Path, help="cache folder (created)")
    p.add_argument(
        "--check",
        type=Path,
        metavar="CACHE_DIR",
        help="only list and verify a cache folder (exit 1 if any entry is bad)",
    )
    p.add_argument(
        "--cache-name", help="model name the entries are stored under (default: --model)"
    )
    p.add_argument("--weights", type=Path, help="checkpoint file or folder (real models)")
    p.add_argument("--allow-download", action="store_true", help="let the hub download weights")
    p.add_argument("--device", default="auto", help="auto (CUDA if present), cpu, cuda, cuda:N")
    p.add_argument("--t-list", help="window ends, seconds from the first frame: 12.5,13,20.25")
    p.add_argument(
        "--segment", type=float, default=10.0, help="protocol segment length [s]; 0 = one"
    )
    p.add_argument(
        "--limit", type=int, default=None, help="at most this many windows (a trial run)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_engine_arguments(p)
    p.add_argument(
        "--workers", type=int, default=None, help="Ray: model actors (all the cluster holds)"
    )
    p.add_argument(
        "--gpus-per-worker",
        type=float,
        default=None,
        help="Ray: GPUs per model actor (1 when the cluster has GPUs, else 0: CPU actors)",
    )
    add_option_arguments(p, exclude=("method",))
    return p


@dataclass
class PredictReport:
    """What a run did: windows planned, computed, kept from the cache, refused by the gate."""

    out: Path
    model: str
    planned: int = 0
    computed: int = 0
    cached: int = 0
    gated: int = 0
    model_s: list[float] = field(default_factory=list)
    workers: dict[str, int] = field(default_factory=dict)  # host:pid -> windows it handled

    def add(self, outcome: WindowOutcome) -> None:
        if outcome.status == "computed":
            self.computed += 1
            self.model_s.append(outcome.model_s)
        elif outcome.status == "cached":
            self.cached += 1
        else:
            self.gated += 1
        self.workers[outcome.worker] = self.workers.get(outcome.worker, 0) + 1

    def summary(self) -> str:
        med = f", median {np.median(self.model_s) * 1e3:.0f} ms per window" if self.model_s else ""
        on = f" on {len(self.workers)} workers" if len(self.workers) > 1 else ""
        return (
            f"{self.out}: model {self.model}: {self.planned} windows{on}, {self.computed} "
            f"computed{med}, {self.cached} already cached, {self.gated} refused by the window "
            "gate"
        )


def window_ends(frame_t_ns: np.ndarray, segment_s: float, window_s: float) -> list[int]:
    """The camera-frame times the evaluation protocol may attempt (sorted, unique)."""
    from ffinit_core.eval.protocol import split_segments

    t = np.asarray(frame_t_ns, dtype=np.int64)
    if segment_s <= 0:
        segment_s = float((t[-1] - t[0]) / 1e9) + 1.0
    ends = {tt for seg in split_segments(t, segment_s, window_s) for tt in seg.attempt_t_ns}
    return sorted(ends)


def parse_t_list(text: str, sequence: Any) -> list[int]:
    """``12.5,13`` (seconds from the first frame) -> nearest camera-frame times [ns]."""
    out = []
    for item in text.split(","):
        try:
            t = float(item)
        except ValueError:
            raise ConfigError("t-list", text, "comma-separated seconds, e.g. 12.5,13.0") from None
        if not 0 <= t <= sequence.duration_s:
            raise ConfigError(
                "t-list", t, f"seconds within the sequence [0, {sequence.duration_s:.2f}]"
            )
        idx = sequence.frames.nearest(sequence.t0_ns + int(round(t * 1e9)))
        out.append(int(sequence.frames.t_ns[idx]))
    return sorted(set(out))


def make_cached_model(args: argparse.Namespace, sequence: Any, lazy: bool) -> Any:
    """The CachedModel that computes missing entries and stores them.

    Emulator profiles go through ``models.factory.make_model`` so the entries carry the
    name and variant (seed, profile, sequence truth) that
    ``ffinit-run --model emulator:<profile> --cache`` looks up;
    with ``--cache-name NAME`` they are stored as NAME, the way a replay-only
    ``--model NAME --cache DIR`` looks them up. Real models are stored under ``--model``
    (or ``--cache-name``). ``lazy``: return only (name, variant) without building a model.
    """
    from ffinit_core.models.cache import CachedModel

    if args.model.startswith("emulator:"):
        from ffinit_core.models.factory import make_model

        if args.cache_name:
            inner = make_model(args.model, sequence, args.seed, None)
            return CachedModel(inner, args.out, args.cache_name)
        return make_model(args.model, sequence, args.seed, args.out)
    from ffinit_core.models.adapters import check_spec, make_real_model

    check_spec(args.model)
    name = args.cache_name or args.model
    if lazy:
        return CachedModel(None, args.out, name)
    inner = make_real_model(args.model, args.weights, args.device, args.allow_download)
    return CachedModel(inner, args.out, name)


def window_images(window: Any, sequence: Any, grid: Any) -> np.ndarray:
    """The window's keyframe images on the model grid (loaded here if the window has none)."""
    images = window.keyframe_images()
    if isinstance(images, np.ndarray):
        return images
    raw = sequence.calib.camera
    return np.stack(
        [grid.remap(sequence.frames.load_image(int(i)), raw) for i in window.frame_index]
    )


@dataclass(frozen=True)
class PredictJob:
    """What a worker needs to predict windows of one sequence: plain and picklable (it is
    shipped to Ray actors); the attribute names are the flags' (``make_cached_model``)."""

    seq: str
    data_root: Path | None
    out: Path
    model: str
    seed: int
    cache_name: str | None
    weights: Path | None
    device: str
    allow_download: bool
    config: Path | None
    overrides: dict

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> PredictJob:
        return cls(
            str(args.seq), args.data_root, args.out, args.model, args.seed, args.cache_name,
            args.weights, args.device, args.allow_download, args.config, option_overrides(args),
        )  # fmt: skip


_LAST_SEQUENCE: dict[tuple, Any] = {}


def _sequence(seq: str, data_root: Path | None) -> Any:
    """The sequence, read once per process (the driver's planning and a local worker share
    it); only the last one is kept."""
    from ffinit_core.session import load_sequence

    key = (seq, None if data_root is None else str(data_root))
    if key not in _LAST_SEQUENCE:
        _LAST_SEQUENCE.clear()
        _LAST_SEQUENCE[key] = load_sequence(seq, data_root)
    return _LAST_SEQUENCE[key]


@dataclass(frozen=True)
class WindowOutcome:
    """What one window came to: ``gated`` (refused by the excitation gate), ``cached``
    (a valid entry exists) or ``computed`` (``model_s`` seconds); ``worker`` = host:pid."""

    status: str
    model_s: float
    worker: str


class WindowPredictor:
    """One sequence and (built on the first miss) one model; called with a window end, it
    skips the window or predicts it and writes the entry. One per worker process: in this
    process (``--engine local``), or in each Ray actor (``--engine ray``), where the model
    is loaded once on the actor's GPU."""

    def __init__(self, job: PredictJob):
        from ffinit_core.camera import model_grid_for
        from ffinit_core.models.cache import CachedModel
        from ffinit_core.options import resolve_config

        self.job = job
        self.sequence = _sequence(job.seq, job.data_root)
        self.config = resolve_config(self.sequence.dataset, job.config, job.overrides)
        self.grid = model_grid_for(self.sequence)
        # A look-up-only twin (same name and variant): a fully cached run never builds the model.
        replay = make_cached_model(job, self.sequence, lazy=True)
        self.replay = CachedModel(None, job.out, replay.name, variant=replay.variant)
        self.model: Any = None
        self.worker = f"{socket.gethostname()}:{os.getpid()}"

    def __call__(self, t_new: int) -> WindowOutcome:
        from ffinit_core.init.records import Failure
        from ffinit_core.init.window import select_window

        window = select_window(self.sequence, int(t_new), self.config)
        if isinstance(window, Failure):
            return WindowOutcome("gated", 0.0, self.worker)
        images = window_images(window, self.sequence, self.grid)
        pred, _, _ = self.replay.lookup(images, self.grid, window.t_ns)
        if pred is not None:
            return WindowOutcome("cached", 0.0, self.worker)
        if self.model is None:
            self.model = make_cached_model(self.job, self.sequence, lazy=False)
        start = time.perf_counter()
        self.model.predict(images, self.grid, window.t_ns)
        return WindowOutcome("computed", time.perf_counter() - start, self.worker)


def main_predict(args: argparse.Namespace, engine: Any = None) -> PredictReport:
    """Plan the windows here, then let the engine's workers skip valid entries and compute
    and write the rest (default: one worker in this process)."""
    from ffinit_core.camera import model_grid_for
    from ffinit_core.eval.engine import LocalEngine, RayEngine
    from ffinit_core.io.dataset_profiles import check_sequence
    from ffinit_core.options import resolve_config

    if args.limit is not None and args.limit < 1:
        raise ConfigError("limit", args.limit, "a positive number of windows")
    job = PredictJob.from_args(args)
    sequence = _sequence(job.seq, job.data_root)
    if not sequence.synthetic:
        for note in check_sequence(sequence):  # raises when calibration and images disagree
            print(f"ffinit-predict: note: {note}", file=sys.stderr)
    config = resolve_config(sequence.dataset, job.config, job.overrides)
    if config.window.window_s >= sequence.duration_s:
        raise ConfigError(
            "window",
            config.window.window_s,
            f"shorter than the sequence ({sequence.duration_s:.2f} s)",
        )
    model_grid_for(sequence)  # a sequence without a model grid is refused before any work
    if args.t_list:
        ends = parse_t_list(args.t_list, sequence)
    else:
        ends = window_ends(sequence.frames.t_ns, args.segment, config.window.window_s)
    if args.limit is not None:
        ends = ends[: args.limit]
    args.out.mkdir(parents=True, exist_ok=True)
    name = make_cached_model(job, sequence, lazy=True).name
    report = PredictReport(out=args.out, model=name, planned=len(ends))
    engine = engine or LocalEngine(1)
    if isinstance(engine, RayEngine):
        results = engine.map_actors(
            partial(WindowPredictor, job), ends, workers=getattr(args, "workers", None),
            gpus_per_worker=_gpus_per_worker(engine, getattr(args, "gpus_per_worker", None)),
        )  # fmt: skip
    else:
        results = engine.map_actors(partial(WindowPredictor, job), ends)
    bar = _bar(len(ends), args.quiet, engine.describe())
    try:
        with closing(results):
            for _, outcome in results:
                report.add(outcome)
                if bar is not None:
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return report


def _gpus_per_worker(engine: Any, asked: float | None) -> float:
    """``--gpus-per-worker``, or 1 when the cluster has GPUs and 0 (CPU workers) otherwise."""
    if asked is not None:
        return float(asked)
    return 1.0 if engine.resources().get("GPU", 0) >= 1 else 0.0


def _bar(total: int, quiet: bool, where: str) -> Any:
    if quiet:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="window", desc=f"predict [{where}]", file=sys.stderr,
                leave=False)  # fmt: skip


def check_cache(cache_dir: Path) -> int:
    """Print one line per entry; 0 when every entry is valid, 1 otherwise."""
    from ffinit_core.models.cache import summarize_cache, verify_cache

    text = summarize_cache(cache_dir)
    print(text or f"{cache_dir}: empty")
    bad = verify_cache(cache_dir)
    print(f"{cache_dir}: {len(bad)} bad entries" if bad else f"{cache_dir}: all entries valid")
    return 1 if bad else 0


def run(args: argparse.Namespace) -> int:
    if args.check is not None:
        return check_cache(args.check)
    overrides = option_overrides(args)
    args.model, args.seed = overrides.get("model"), overrides.get("seed", 0)
    for name, value in (("seq", args.seq), ("model", args.model), ("out", args.out)):
        if value is None:
            raise ConfigError(name, None, f"--{name} (or --check CACHE_DIR alone)")
    if args.out.exists() and not args.out.is_dir():
        raise ConfigError("out", str(args.out), "a cache folder, not an existing file")
    if args.engine == "local" and (args.workers is not None or args.gpus_per_worker is not None):
        raise ConfigError("engine", "local", "--engine ray with --workers / --gpus-per-worker")
    with make_engine(args) as engine:
        print(main_predict(args, engine).summary())
    return 0


def main(argv: list[str] | None = None) -> int:
    return launch(
        "ffinit-predict", build_parser, run, argv,
        on_interrupt="rerun the same command: valid cache entries are kept",
    )  # fmt: skip


if __name__ == "__main__":
    # Through the module, not __main__: Ray ships WindowPredictor by reference then.
    from app import cli_predict

    sys.exit(cli_predict.main())
