"""Parameter sweeps: the paper's ablations (K, window, keyframes, grid, RANSAC, ...).

``parse_sweep("K=25,50,100")`` -> ("K", [25, 50, 100]); each value runs the whole protocol in
its own folder (so each is resumable on its own), then one table and one plot per parameter.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ffinit_core.errors import ConfigError
from ffinit_core.eval.figures import sweep_plot
from ffinit_core.eval.protocol import AttemptRecord, SegmentOutcome
from ffinit_core.eval.report import (
    MethodSummary,
    criterion_text,
    method_table,
    summarize_method,
)
from ffinit_core.io.atomic import write_text_atomic
from ffinit_core.methods import label as method_label
from ffinit_core.options import OPTIONS, canonical_name, sweepable


def parse_sweep(text: str) -> tuple[str, list[Any]]:
    """``NAME=v1,v2,...`` -> (canonical option name, checked values); ConfigError when
    malformed. NAME is any sweepable option of the table (or an alias of one)."""
    name, sep, rest = text.partition("=")
    if not sep or not rest.strip() or not name.strip():
        raise ConfigError("sweep", text, "NAME=v1,v2,... e.g. K=25,50,100,200")
    try:
        param = canonical_name(name)
    except ConfigError:
        param = None
    if param is None or not OPTIONS[param].sweep:
        raise ConfigError("sweep", text, f"a sweepable option: {', '.join(sweepable())}")
    try:
        values = [OPTIONS[param].parse(item) for item in rest.split(",")]
    except ConfigError as exc:
        raise ConfigError(f"sweep {param}", exc.value, exc.expected) from None
    if len(set(values)) != len(values):
        raise ConfigError("sweep", text, "distinct values")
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
    parts = [f"# Sweep over {param}", ""]
    for m in methods:
        table_rows = []
        for v in values:
            segs, atts = results[v]
            r = summarize_method(m, segs, atts)
            rows[(str(v), m)] = r
            r_view = MethodSummary(**{**r.__dict__, "method": str(v)})
            table_rows.append(r_view)
        parts += [f"## {method_label(m)}", "", method_table(table_rows, first=param), ""]
    bound = "each row's track_ate_bound" if param == "track_ate_bound" else "track_ate_bound"
    parts[2:2] = [criterion_text(list(rows.values()), bound), ""]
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
