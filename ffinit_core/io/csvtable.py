"""Strict reader for the timestamped CSV files of the ASL layout.

Every problem (missing file, wrong column count, truncated row, non-numeric or NaN value,
unsorted or duplicated timestamps) raises DataError naming the file, the 1-based line and
what was expected, so a user can open the file at that line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ffinit_core.errors import DataError

#: The range of an int64 timestamp in ns (a longer integer would overflow numpy's int64).
INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1


@dataclass
class CsvTable:
    """Rows of a timestamped CSV: t_ns [M] int64 strictly increasing, values [M, C] float64
    (numeric columns) or strings [M] (a single text column such as an image file name)."""

    path: Path
    t_ns: np.ndarray
    values: np.ndarray
    strings: list[str] | None
    lines: np.ndarray  # 1-based line number of each row


def require_file(path: Path, what: str) -> Path:
    """The path if it is a file, else DataError saying what the file should have held."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, None, f"an existing file ({what})", "no such file")
    return path


def read_csv_table(
    path: Path | str,
    n_cols: int | tuple[int, ...],
    what: str,
    text_column: bool = False,
) -> CsvTable:
    """Read a CSV whose first column is an int64 timestamp in ns.

    n_cols: the allowed total column count(s). text_column: the second (and last) column is
    text (cam0/data.csv file names) instead of numbers. ``#`` lines and blank lines are skipped.
    """
    path = require_file(Path(path), what)
    allowed = (n_cols,) if isinstance(n_cols, int) else tuple(n_cols)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(path, None, f"a readable text file ({what})", str(exc)) from exc
    t_list: list[int] = []
    rows: list[list[float]] = []
    strings: list[str] = []
    lines: list[int] = []
    width: int | None = None
    seen_row = False
    expect = " or ".join(str(n) for n in allowed)
    text = text.removeprefix("\ufeff")  # a BOM from spreadsheet exports
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        cells = [c.strip() for c in line.split(",")]
        first_row, seen_row = not seen_row, True
        if first_row and not any(_is_float(c) for c in cells):
            continue  # a header without '#' (names only; a bad stamp before numbers is a row)
        if len(cells) not in allowed or (width is not None and len(cells) != width):
            need = str(width) if width is not None else expect
            raise DataError(
                path, lineno, f"{need} comma-separated columns ({what})", f"{len(cells)}"
            )
        width = len(cells)
        try:
            t = int(cells[0])
        except ValueError:
            raise DataError(
                path, lineno, "an integer timestamp in nanoseconds", repr(cells[0])
            ) from None
        if not INT64_MIN <= t <= INT64_MAX:
            raise DataError(path, lineno, "a timestamp that fits int64 nanoseconds", cells[0])
        if t_list and t <= t_list[-1]:
            kind = "a duplicated" if t == t_list[-1] else "a decreasing"
            raise DataError(
                path,
                lineno,
                f"strictly increasing timestamps (previous {t_list[-1]} on line {lines[-1]})",
                f"{kind} timestamp {t}",
            )
        if text_column:
            if not cells[1]:
                raise DataError(path, lineno, "a file name in column 2", "an empty cell")
            strings.append(cells[1])
        else:
            try:
                vals = [float(c) for c in cells[1:]]
            except ValueError:
                bad = next(c for c in cells[1:] if not _is_float(c))
                raise DataError(path, lineno, "numbers in every column", repr(bad)) from None
            if not all(math.isfinite(v) for v in vals):
                raise DataError(path, lineno, "finite numbers in every column", "NaN or inf")
            rows.append(vals)
        t_list.append(t)
        lines.append(lineno)
    if not t_list:
        raise DataError(path, None, f"at least one data row ({what})", "none")
    ncol = (width or 1) - 1
    values = np.zeros((len(t_list), 0)) if text_column else np.asarray(rows).reshape(-1, ncol)
    return CsvTable(
        path,
        np.asarray(t_list, dtype=np.int64),
        values,
        strings if text_column else None,
        np.asarray(lines, dtype=np.int64),
    )


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True
