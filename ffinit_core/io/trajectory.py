"""TUM trajectory files (``t tx ty tz qx qy qz qw``, t in seconds), readable by evo."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ffinit_core.errors import DataError
from ffinit_core.io.atomic import write_text_atomic
from ffinit_core.io.csvtable import INT64_MAX, INT64_MIN, require_file
from ffinit_core.types import NS_PER_S


def write_tum(path: Path | str, t_ns: np.ndarray, p_xyz: np.ndarray, q_xyzw: np.ndarray) -> Path:
    """Write poses atomically in TUM format; t_ns [N] int64, p_xyz [N,3], q_xyzw [N,4]."""
    t_ns = np.asarray(t_ns, dtype=np.int64).reshape(-1)
    p = np.asarray(p_xyz, dtype=np.float64).reshape(-1, 3)
    q = np.asarray(q_xyzw, dtype=np.float64).reshape(-1, 4)
    if not (len(t_ns) == len(p) == len(q)):
        raise DataError(
            path,
            None,
            "as many positions and quaternions as times",
            f"{len(t_ns)} times, {len(p)} positions, {len(q)} quaternions",
        )
    lines = ["# t tx ty tz qx qy qz qw"]
    for t, pi, qi in zip(t_ns, p, q, strict=True):
        # Seconds with 9 decimals keep the nanosecond key exact.
        sec, ns = divmod(int(t), NS_PER_S)
        vals = " ".join(f"{x:.9f}" for x in (*pi, *qi))
        lines.append(f"{sec}.{ns:09d} {vals}")
    write_text_atomic(path, "\n".join(lines) + "\n")
    return Path(path)


def read_tum(path: Path | str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_ns [N] int64, p_xyz [N,3], q_xyzw [N,4]) of a TUM file (space or comma separated)."""
    path = require_file(Path(path), "TUM trajectory: t tx ty tz qx qy qz qw")
    t_list, rows = [], []
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(path, None, "a readable text file (TUM trajectory)", str(exc)) from None
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        cells = line.replace(",", " ").split()
        if len(cells) != 8:
            raise DataError(path, lineno, "8 columns: t tx ty tz qx qy qz qw", str(len(cells)))
        try:
            t_list.append(_seconds_to_ns(cells[0]))
            vals = [float(c) for c in cells[1:]]
        except (ValueError, OverflowError):
            raise DataError(path, lineno, "numbers in every column", line) from None
        if not INT64_MIN <= t_list[-1] <= INT64_MAX:
            raise DataError(path, lineno, "a time that fits int64 nanoseconds", cells[0])
        if not all(math.isfinite(v) for v in vals):
            raise DataError(path, lineno, "finite numbers in every column", "NaN or inf")
        if len(t_list) > 1 and t_list[-1] <= t_list[-2]:
            raise DataError(path, lineno, "strictly increasing times", cells[0])
        rows.append(vals)
    if not rows:
        raise DataError(path, None, "at least one pose", "none")
    arr = np.asarray(rows)
    return np.asarray(t_list, dtype=np.int64), arr[:, :3], arr[:, 3:]


def _seconds_to_ns(text: str) -> int:
    """Exact decimal seconds to int ns (float64 would lose the last digits)."""
    if "e" in text.lower():
        return int(round(float(text) * NS_PER_S))
    whole, _, frac = text.partition(".")
    sign = -1 if whole.startswith("-") else 1
    frac = (frac + "000000000")[:9]
    return int(whole or "0") * NS_PER_S + sign * int(frac)
