"""Cells: ours beside the paper's (``paper → ours (ratio)``), and our values of each table's
cells from the runs' results."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
from paper_tables import CALIBRATED, PAPER, PaperTable, parse_cell

from reproduce.results import Results
from reproduce.runs import GROUPS, METHOD_OF, PAPER_SEQ
from reproduce.statistics import InitOnly, Stats, stats


# ---------------------------------------------------------------------------- formatting
def _decimals(text: str) -> int:
    return len(text.split(".")[1]) if "." in text else 0


def format_cell(paper: str, ours: Any, calibrated: bool = False) -> str:
    """``paper → ours (ratio)``: ours with the paper's decimals, ratio = ours / paper per
    component (``–`` where either is missing); ✓/✗ cells say "same" or "differs"; ``‡``
    marks a calibrated cell. ours None: not run."""
    mark = "‡ " if calibrated else ""
    p = parse_cell(paper)
    if ours is None:
        return f"{mark}{paper} → n/r"
    if isinstance(p, bool):
        o = bool(ours)
        return f"{mark}{paper} → {'✓' if o else '✗'}" + ("" if o == p else " (differs)")
    o = ours if isinstance(ours, tuple) else (ours,)
    if all(x is None for x in o):
        return f"{mark}{paper} → –"
    parts = [x.strip() for x in paper.split("/")]
    shown, ratios = [], []
    for k, (pk, ok) in enumerate(zip(p, o, strict=True)):
        d = _decimals(parts[k])
        shown.append(
            "–" if ok is None else f"{ok:.{d}f}" + ("°" if isinstance(ok, InitOnly) else "")
        )
        ratios.append("–" if ok is None or pk is None or pk == 0 else f"{ok / pk:.2f}")
    return f"{mark}{paper} → {'/'.join(shown)} ({'/'.join(ratios)})"


def markdown_table(
    table: PaperTable,
    ours: dict[tuple[str, str], Any],
    rows: Iterable[str],
    columns: Iterable[str],
    first: str = "",
    extra: dict[str, dict[str, str]] | None = None,
) -> str:
    """The rows x columns of a paper table with our cells (missing key: not run)."""
    columns = list(columns)
    lines = [f"| {first} | " + " | ".join(columns) + " |", "|" + "---|" * (len(columns) + 1)]
    for r in rows:
        cells = []
        for c in columns:
            if extra and c in extra:
                cells.append(extra[c].get(r, "–"))
                continue
            paper = table.cell(r, c) if r in table.rows else "-"
            cells.append(format_cell(paper, ours.get((r, c)), (table.label, r, c) in CALIBRATED))
        lines.append(f"| {r} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- our cells
def run_stats(res: Results, run: str, method: str, seqs: Iterable[str] | None = None) -> Stats:
    if run not in res:
        raise KeyError(run)
    return stats(res[run].select(method, seqs))


def _per_seq_linear(res: Results, run: str, method: str, seqs: tuple[str, ...]) -> dict:
    """Column -> (gravity, velocity): per sequence, and the mean of the sequences."""
    out = {}
    vals = []
    for q in seqs:
        st = run_stats(res, run, method, [q])
        out[PAPER_SEQ[q]] = (st.grav_lin, st.vel_lin)
        vals.append(out[PAPER_SEQ[q]])
    g = [v[0] for v in vals if v[0] is not None]
    v = [v[1] for v in vals if v[1] is not None]
    out["mean"] = (float(np.mean(g)) if g else None, float(np.mean(v)) if v else None)
    return out


def linear_cells(res: Results, rows: dict[str, tuple[str, str]], seqs: tuple[str, ...]) -> dict:
    cells = {}
    for row, (run, method) in rows.items():
        if run not in res:
            continue
        for col, val in _per_seq_linear(res, run, method, seqs).items():
            cells[(row, col)] = val
    return cells


def summary_cells(res: Results, run: str, columns: Iterable[str]) -> dict:
    cells = {}
    if run not in res:
        return cells
    for col in columns:
        if col not in METHOD_OF or METHOD_OF[col] not in res[run].run.methods:
            continue
        st = run_stats(res, run, METHOD_OF[col])
        cells[("Win. ATE", col)] = st.win_ate
        cells[("Traj. ATE", col)] = st.traj_ate
        cells[("T_tot", col)] = st.T_tot
        cells[("SR", col)] = st.sr
    return cells


def ablation_row(st: Stats) -> dict[str, Any]:
    """The paper's ablation columns from our stats."""
    return {
        "Grav. Lin. (°)": st.grav_lin, "Vel. Lin. (m/s)": st.vel_lin,
        "Scale Lin. (%)": st.scale_lin, "Scale NL. (%)": st.scale_nl,
        "Win. ATE (°/m)": st.win_ate, "Traj. ATE (°/m)": st.traj_ate,
        "T_tot (s)": st.T_tot, "SR (%)": st.sr,
    }  # fmt: skip


def ablation_cells(res: Results, rows: dict[str, tuple[str, str]]) -> dict:
    cells = {}
    for row, (run, method) in rows.items():
        if run in res:
            for col, v in ablation_row(run_stats(res, run, method)).items():
                cells[(row, col)] = v
    return cells


def self_collected_cells(res: Results, run: str = "degraded_2s") -> dict:
    cells = {}
    if run not in res:
        return cells
    table = PAPER["tab:self_collected"]
    for col in table.columns:
        method = METHOD_OF.get(col)
        if method is None or method not in res[run].run.methods:
            continue
        flags = []
        for seq in GROUPS["degraded"]:
            segs = res[run].select(method, [seq])
            if not segs:
                continue
            st = stats(segs)
            ok = (st.tracked if st.tracked is not None else st.initialized) == st.segments
            cells[(seq, col)] = ok
            flags.append(ok)
        if flags:
            cells[("SR (%)", col)] = 100.0 * sum(flags) / len(flags)
    return cells
