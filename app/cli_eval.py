"""ffinit-eval: the paper's evaluation protocol with tables, figures, sweeps and poses.

    ffinit-eval --seq room1 --methods ff,sc,dongsi --model vggt --out results/room1
    ffinit-eval --seq room1 --methods ff --out results/init-only --no-track
    ffinit-eval --seq room1 --methods ff --out results/K --sweep K=25,50,100,200
    ffinit-eval --seq room1 --methods ff,dongsi --out results/tex --world texture.contrast=10,45
    ffinit-eval --seq room1 --methods ff,sc --out results/r1 --engine ray --ray-address auto
    ffinit-eval --seq lowtex --methods ff,sc --out results/lowtex --explain --jobs 2

A thin shell over ffinit_core.eval (the launcher's error boundary: a known problem is one
line on stderr and exit 2), resumable (rerun the same command after an interruption).
Every option of the table is a flag (``--describe``); ``--methods`` lists registered ones.
``--explain`` then attributes every failed attempt to a cause (ffinit_core.explain;
explanations.jsonl, causes.md, figures/failure_causes.png, a section of summary.md).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from app.cli_common import (
    OneLineParser,
    add_engine_arguments,
    add_option_arguments,
    launch,
    make_engine,
    option_overrides,
)
from ffinit_core.errors import ConfigError, FFInitError
from ffinit_core.methods import method_names
from ffinit_core.options import OPTIONS, read_config_file, sweepable


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="ffinit-eval", description=__doc__.split("\n")[0])
    p.add_argument(
        "--seq",
        action="append",
        required=True,
        help="sample name (room1), real name under --data-root, or a path; repeatable",
    )
    p.add_argument(
        "--methods",
        default=",".join(method_names()),
        help=f"comma list of registered methods ({', '.join(method_names())})",
    )
    p.add_argument("--out", required=True, type=Path, help="output folder (resumable)")
    p.add_argument("--segment", type=float, default=10.0, help="segment length in s (10)")
    p.add_argument(
        "--jobs",
        type=int,
        default=None,
        help="local: worker processes over segments (1); ray: segments in flight (all)",
    )
    p.add_argument("--rrd", action="store_true", help="record all attempts to OUT/attempts.rrd")
    p.add_argument(
        "--sweep",
        action="append",
        default=[],
        metavar="NAME=v1,v2",
        help=f"sweep an option ({', '.join(sweepable())}); repeatable",
    )
    p.add_argument(
        "--world",
        action="append",
        default=[],
        metavar="NAME=v1,v2",
        help="sweep a world parameter of the calibration registry (texture.contrast, "
        "imu.gyro_noise, ...; a vector's norm): each simulated --seq re-rendered per level "
        "(cached in OUT/world_NAME/); repeatable",
    )
    p.add_argument("--cache", type=Path, default=None, help="prediction cache folder")
    p.add_argument("--data-root", type=Path, default=None, help="folder of real sequences")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--no-track",
        action="store_true",
        help="do not track the successes (SR_init only: the initialization-only protocol)",
    )
    p.add_argument(
        "--explain",
        action="store_true",
        help="attribute every failed attempt to a cause (docs/explain.md)",
    )
    p.add_argument(
        "--explain-limit",
        type=int,
        default=None,
        metavar="N",
        help="explain at most N failed attempts per sequence and method (evenly spaced)",
    )
    add_engine_arguments(p)
    add_option_arguments(p, exclude=("method",))
    return p


def parse_methods(text: str) -> list[str]:
    """``ff,sc`` -> registered method names, in order (ConfigError naming --methods)."""
    names = [m.strip() for m in text.split(",") if m.strip()]
    known = method_names()
    if not names or any(m not in known for m in names):
        raise ConfigError("methods", text, f"a comma list of {', '.join(known)}")
    return names


class RrdRecorder:
    """One recording of every attempt of the run (the app's Rerun sink, one per sequence,
    sharing one book); saved to ``path`` at the end, also after an interruption."""

    def __init__(self, path: Path, source: Any):
        from app.recording import RecordingBook  # lazily: rerun is only needed with --rrd

        self.path = path
        self.source = source
        self.book = RecordingBook()
        self.sinks: dict[str, Any] = {}
        self.count = 0
        self.keyframes = 5

    def _sink(self, seq: str) -> Any:
        if seq not in self.sinks:
            from app.rerun_sink import RerunSink

            sequence = self.source.sequence(seq)
            grid = None
            try:
                from ffinit_core.camera import model_grid_for

                grid = model_grid_for(sequence)
            except (ImportError, FFInitError, ValueError):
                grid = None  # frusta are drawn without the model grid
            self.sinks[seq] = RerunSink(sequence=sequence, grid=grid, book=self.book)
        return self.sinks[seq]

    def observers(self, seq: str, method: str) -> tuple:
        return (self._sink(seq),)

    def wrap(self, seq: str, method: str, attempt: Any) -> Any:
        from app.overview import config_id

        sink = self._sink(seq)
        params = {"seq": seq, "method": method, "model": self.source.model,
                  **self.source.overrides}  # fmt: skip
        cid = config_id(params)  # each method's overview apart from the others'

        def recorded(t_new_ns: int) -> Any:
            sink.begin_attempt(self.count, t_new_ns, params)
            self.count += 1
            try:
                result = attempt(t_new_ns)
            except Exception as exc:
                sink.log_exception(exc)
                sink.end_attempt()
                raise
            sink.end_attempt()
            failure = getattr(result, "failure", None)
            sink.log_overview_entry(
                t_new_ns,
                "success" if failure is None else failure.category,
                "" if failure is None else failure.reason,
                (getattr(result, "errors", None) or {}).get("gravity_deg_refined"),
                cid,
            )
            return result

        return recorded

    def save(self) -> Path:
        try:
            from layouts.blueprints import overview

            blueprint = overview(self.keyframes)
        except ImportError:
            blueprint = None
        return self.book.save(self.path, force=True, blueprint=blueprint)


def _evaluate(
    out: Path,
    seqs: list[str],
    methods: list[str],
    source: Any,
    args: Any,
    recorder: Any,
    engine: Any,
    sweep: str = "",
) -> tuple[list, list]:
    from ffinit_core.eval.figures import write_figures
    from ffinit_core.eval.report import write_tables
    from ffinit_core.eval.runner import run_protocol

    run = run_protocol(
        out,
        seqs,
        methods,
        source,
        segment_s=args.segment,
        sweep=sweep,
        progress=not args.no_progress,
        recorder=recorder,
        engine=engine,
        track=not args.no_track,
    )
    notes = [
        f"Model: {source.model}; segment {args.segment:g} s; "
        f"{len(run.segments)} segments, {len(run.attempts)} attempts"
        + ("." if args.no_track else "; each success tracked to its segment's end.")
    ]
    bound = _ate_bound(source, seqs[0], methods[0])
    write_tables(out, run.segments, run.attempts, methods, notes=notes, ate_bound_m=bound)
    write_figures(out, run.segments, run.attempts, methods, bound)
    _consistency(out, run.attempts, methods)
    if args.explain:
        _explain(out, run.attempts, methods, source, args, engine)
    return run.segments, run.attempts


def _consistency(out: Path, attempts: list, methods: list[str]) -> None:
    """consistency.md and figures/consistency.png: the NEES of every method (issue 25)."""
    from ffinit_core.eval.consistency import consistency_markdown
    from ffinit_core.eval.figures import nees_figure
    from ffinit_core.io.atomic import write_text_atomic
    from ffinit_core.methods import label

    write_text_atomic(out / "consistency.md", consistency_markdown(attempts, methods, label))
    nees_figure(attempts, methods, out / "figures" / "consistency.png")


def _ate_bound(source: Any, seq: Any, method: str) -> float:
    """The Traj. ATE bound of the run's configuration (a source without configurations,
    e.g. a scripted one in the tests, has the option table's default)."""
    from ffinit_core.options import InitConfig

    config_of = getattr(source, "config", None)
    config = config_of(seq, method) if config_of is not None else InitConfig()
    return config.track.ate_bound_m


def _explain(out: Path, attempts: list, methods: list[str], source: Any, args: Any,
             engine: Any) -> None:  # fmt: skip
    """--explain: explanations.jsonl, causes.md, the figure and summary.md's section."""
    from ffinit_core.eval.causes import causes_markdown, explain_failures
    from ffinit_core.eval.figures import failure_causes
    from ffinit_core.io.atomic import write_text_atomic

    rows = explain_failures(out, attempts, source, limit=args.explain_limit, engine=engine,
                            progress=not args.no_progress)  # fmt: skip
    section = causes_markdown(rows, methods, args.explain_limit)
    write_text_atomic(out / "causes.md", section)
    failure_causes(rows, methods, out / "figures" / "failure_causes.png")
    summary = out / "summary.md"
    write_text_atomic(summary, summary.read_text() + "\n" + section)


def run(args: argparse.Namespace) -> int:
    from ffinit_core.eval.source import PipelineSource
    from ffinit_core.eval.sweep import parse_sweep, sweep_label, write_sweep_outputs
    from ffinit_core.eval.world_sweep import parse_world, plan_world

    methods = parse_methods(args.methods)
    sweeps = [parse_sweep(s) for s in args.sweep]
    worlds = [parse_world(s) for s in args.world]
    overrides = option_overrides(args)
    if args.config is not None:
        overrides = {**read_config_file(args.config), **overrides}
    model = overrides.pop("model", OPTIONS["model"].default)
    source = PipelineSource(
        model=model,
        overrides=overrides,
        data_root=None if args.data_root is None else str(args.data_root),
        cache_dir=None if args.cache is None else str(args.cache),
    )
    seqs = [source.register(s) for s in args.seq]
    if worlds and (sweeps or args.rrd):
        raise ConfigError("world", args.world[0], "a run without --sweep and --rrd")
    # every world level checked against each sequence's rig and scene before any work (the
    # sequences are the specs to re-render: they need not be rendered themselves)
    world_plans = [plan_world(args.out, name, values, args.seq) for name, values in worlds]
    for label in [] if worlds else seqs:
        source.sequence(label)  # a bad --seq is reported before any work
    out: Path = args.out
    if out.exists() and not out.is_dir():
        raise ConfigError("out", str(out), "an output folder, not an existing file")
    if args.explain_limit is not None and args.explain_limit < 1:
        raise ConfigError("explain-limit", args.explain_limit, "at least 1 attempt")
    engine = make_engine(args, args.jobs)
    recorder = None
    if args.rrd:
        if args.engine == "ray" or (args.jobs or 1) > 1:
            print("ffinit-eval: --rrd records in this process: running here, one process",
                  file=sys.stderr)  # fmt: skip
            from ffinit_core.eval.engine import LocalEngine

            engine = LocalEngine(1)
        recorder = RrdRecorder(out / "attempts.rrd", source)
        recorder.keyframes = source.config(seqs[0], methods[0]).window.keyframes
    try:
        with engine:
            if not sweeps and not worlds:
                _evaluate(out, seqs, methods, source, args, recorder, engine)
                print((out / "summary.md").read_text())
            for plan in world_plans:
                results = {}
                for v in plan.values:
                    paths = plan.render(v, progress=not args.no_progress)
                    sub = replace(source, seqs=dict(paths))
                    label = sweep_label(plan.name, v)
                    results[v] = _evaluate(plan.folder / label, list(paths), methods, sub,
                                           args, recorder, engine, sweep=label)  # fmt: skip
                md, _ = write_sweep_outputs(plan.folder, plan.name, plan.values, results,
                                            methods)  # fmt: skip
                print(md.read_text())
            for param, values in sweeps:
                results = {}
                for v in values:
                    sub = source.with_overrides(**{param: v})
                    label = sweep_label(param, v)
                    results[v] = _evaluate(out / f"sweep_{param}" / label, seqs, methods, sub,
                                           args, recorder, engine, sweep=label)  # fmt: skip
                md, _ = write_sweep_outputs(out, param, values, results, methods)
                print(md.read_text())
    finally:
        if recorder is not None and len(recorder.book):
            print(f"ffinit-eval: recording of {recorder.count} attempts in {recorder.save()}")
    print(f"ffinit-eval: outputs in {out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return launch(
        "ffinit-eval", build_parser, run, argv, on_interrupt="rerun the same command to resume"
    )


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
