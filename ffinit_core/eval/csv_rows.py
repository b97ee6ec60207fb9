"""Dataclass rows <-> CSV cells, one codec for every table of the evaluation.

A field's type says how its cell reads and writes: ``str`` as is, ``int`` in decimal, a
``bool`` as ``1`` / ``0`` (``bool | None``: empty for None), a ``float`` as its exact
``repr`` (empty for None and NaN), a ``dict`` as compact JSON. A field whose metadata is
``MS`` holds milliseconds: written to 1 µs (``%.3f``; a dict's values rounded to 3
decimals, its keys sorted). A cell missing from a row reads as empty (files written before
a column was added).
"""

from __future__ import annotations

import functools
import json
import math
import typing
from dataclasses import fields
from typing import Any

#: Field metadata of a millisecond column (written to 1 µs).
MS = {"csv": "ms"}


@functools.cache
def _kinds(cls: type) -> tuple[tuple[str, Any, bool], ...]:
    """(name, type, milliseconds) of every field of the dataclass, in order."""
    hints = typing.get_type_hints(cls)
    return tuple((f.name, hints[f.name], f.metadata.get("csv") == "ms") for f in fields(cls))


def columns(cls: type) -> list[str]:
    return [name for name, _, _ in _kinds(cls)]


def to_row(obj: Any) -> dict[str, str]:
    """The CSV cells of a dataclass row."""
    row = {}
    for name, kind, ms in _kinds(type(obj)):
        value = getattr(obj, name)
        if kind is dict:
            value = {k: round(float(v), 3) for k, v in sorted(value.items())} if ms else value
            row[name] = json.dumps(value, separators=(",", ":"))
        elif ms:
            row[name] = "" if value is None else f"{value:.3f}"
        else:
            row[name] = cell(value)
    return row


def from_row(cls: type, row: dict[str, str]) -> Any:
    """A dataclass row back from its CSV cells."""
    return cls(**{name: _read(kind, row.get(name, "")) for name, kind, _ in _kinds(cls)})


def _read(kind: Any, text: str) -> Any:
    if kind is str:
        return text
    if kind is int:
        return int(text)
    if kind is bool:
        return text == "1"
    if kind == bool | None:
        return None if text == "" else text == "1"
    if kind is dict:
        return json.loads(text) if text else {}
    return read_float(text)


def cell(value: Any) -> str:
    """One value's cell: empty for None and NaN, 1 / 0 for a bool, a float's exact repr."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    return str(value)


def read_float(text: str) -> float | None:
    return None if text == "" else float(text)
