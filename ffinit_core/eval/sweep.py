"""Parameter sweeps: the paper's ablations (K, window, keyframes, grid, RANSAC threshold).

``parse_sweep("K=25,50,100")`` -> ("K", [25, 50, 100]); each value runs the whole protocol in
its own folder (so each is resumable on its own), then one table and one plot per parameter.
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any

from ffinit_core.errors import ConfigError
from ffinit_core.eval.figures import sweep_plot
from ffinit_core.eval.protocol import AttemptRecord, SegmentOutcome
from ffinit_core.eval.report import (
    CRITERION,
    METHOD_LABELS,
    MethodSummary,
    method_table,
    summarize_method,
)
from ffinit_core.init.config import InitConfig
from ffinit_core.io.atomic import write_text_atomic

#: Accepted names on the command line -> InitConfig field.
SWEEP_ALIASES = {
    "K": "K",
    "k": "K",
    "window": "window_s",
    "window_s": "window_s",
    "keyframes": "keyframes",
    "grid": "grid_n",
    "grid_n": "grid_n",
    "ransac_threshold": "ransac_threshold",
    "ransac-threshold": "ransac_threshold",
    "ransac_thr": "ransac_threshold",
}


def parse_sweep(text: str) -> tuple[str, list[Any]]:
    """``NAME=v1,v2,...`` -> (InitConfig field, typed values); ConfigError when malformed."""
    name, sep, rest = text.partition("=")
    name = name.strip()
    if not sep or not rest.strip():
        raise ConfigError("sweep", text, "NAME=v1,v2,... e.g. K=25,50,100,200")
    if name not in SWEEP_ALIASES:
        raise ConfigError("sweep", text, f"a sweepable parameter: {', '.join(SWEEP_ALIASES)}")
    param = SWEEP_ALIASES[name]
    default = next(f.default for f in fields(InitConfig) if f.name == param)
    cast = type(default)
    values = []
    for item in rest.split(","):
        item = item.strip()
        try:
            values.append(cast(item) if cast is not int else int(item))
        except ValueError as exc:
            raise ConfigError("sweep", text, f"{cast.__name__} values for {param}") from exc
    if len(set(values)) != len(values):
        raise ConfigError("sweep", text, "distinct values")
    for v in values:  # reject bad values before any work starts
        InitConfig.for_dataset("tumvi", **{param: v})
    return param, values


def sweep_label(param: str, value: Any) -> str:
    return f"{param}={value}"


def sweep_markdown(
    param: str,
    values: list[Any],
    results: dict[Any, tuple[list[SegmentOutcome], list[AttemptRecord]]],
    methods: list[str],
) -> tuple[str, dict]:
    """One table per method with a row per swept value; returns the text and the rows."""
    rows: dict[tuple[str, str], MethodSummary] = {}
    parts = [f"# Sweep over {param}", "", CRITERION, ""]
    for m in methods:
        table_rows = []
        for v in values:
            segs, atts = results[v]
            r = summarize_method(m, segs, atts)
            rows[(str(v), m)] = r
            r_view = MethodSummary(**{**r.__dict__, "method": str(v)})
            table_rows.append(r_view)
        parts += [f"## {METHOD_LABELS.get(m, m)}", "", method_table(table_rows, first=param), ""]
    return "\n".join(parts), rows


def write_sweep_outputs(
    out_dir: Path,
    param: str,
    values: list[Any],
    results: dict[Any, tuple[list[SegmentOutcome], list[AttemptRecord]]],
    methods: list[str],
) -> tuple[Path, Path]:
    text, rows = sweep_markdown(param, values, results, methods)
    md = Path(out_dir) / f"sweep_{param}.md"
    write_text_atomic(md, text)
    png = sweep_plot(
        param, [str(v) for v in values], rows, methods, Path(out_dir) / f"sweep_{param}.png"
    )
    return md, png
