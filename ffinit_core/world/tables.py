"""The registry as Markdown tables (docs/simulation.md, docs/emulator.md are generated from
these by benchmarks/write_registry_docs.py; tests/test_registry_docs.py checks they match).

A doc holds each table between ``<!-- registry: NAME -->`` and ``<!-- end registry -->``;
``TABLES`` says which areas each NAME shows.
"""

from __future__ import annotations

import re
from typing import Any

from ffinit_core.world.registry import Entry, Registry

#: Table name -> the registry areas it lists.
TABLES = {
    "sensors": ("rig", "imu", "calib"),
    "images": ("image", "texture", "scene"),
    "emulator": ("emulator",),
}
BEGIN = "<!-- registry: {name} -->"
END = "<!-- end registry -->"


def format_value(value: Any) -> str:
    """A value as a table cell: numbers to 4 significant digits, short vectors in full,
    matrices and long tables by their shape and ends."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, tuple):
        if not value:
            return "none"
        if isinstance(value[0], tuple):
            return f"{len(value)}×{len(value[0])} matrix"
        if len(value) > 4:
            return f"{len(value)} values, {format_value(value[0])} … {format_value(value[-1])}"
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    return str(value)


def _source(e: Entry) -> str:
    text = e.source
    if e.fit is not None:
        cells = "; ".join(f"{t} {r} / {c}" for t, r, c in e.fit.cells)
        text = (f"fitted to {e.fit.target}, on {e.fit.sequence}, by {e.fit.script}"
                + (f" (cells: {cells})" if cells else "") + f". {e.source}")  # fmt: skip
    return text.replace("|", "\\|")


def markdown_table(registry: Registry, areas: tuple[str, ...]) -> str:
    """One row per entry of these areas: name, scope, value, unit, provenance, where from."""
    lines = [
        "| parameter | scope | value | unit | provenance | from |",
        "|---|---|---|---|---|---|",
    ]
    for e in registry.entries:
        if e.area not in areas:
            continue
        lines.append(
            f"| `{e.name}` | {e.scope} | {format_value(e.value)} | {e.unit} | {e.provenance} "
            f"| {_source(e)} |"
        )
    return "\n".join(lines)


def replace_tables(text: str, registry: Registry) -> str:
    """text with every marked table regenerated (unknown names left as they are)."""
    for name, areas in TABLES.items():
        begin = BEGIN.format(name=name)
        pattern = re.compile(re.escape(begin) + r"\n.*?" + re.escape(END), re.S)
        table = markdown_table(registry, areas)
        text = pattern.sub(lambda _m, t=table, b=begin: f"{b}\n{t}\n{END}", text)
    return text


def tables_in(text: str) -> dict[str, str]:
    """The marked tables of a doc: {name: table text}."""
    out = {}
    for name in TABLES:
        m = re.search(re.escape(BEGIN.format(name=name)) + r"\n(.*?)\n" + re.escape(END),
                      text, re.S)  # fmt: skip
        if m:
            out[name] = m.group(1)
    return out
