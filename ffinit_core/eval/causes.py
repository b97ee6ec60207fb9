"""Failures by cause: every failed attempt of a protocol run explained (ffinit_core.explain).

``explain_failures`` takes the protocol's rows, explains each failed attempt (optionally an
evenly spaced ``limit`` of them per sequence and method) on an engine (``engine.py``: this
process or a process pool, one session per sequence and process, so the prediction memo and
the prediction cache are reused), and keeps the explanations in ``explanations.jsonl``
(resumable: an attempt explained before is not explained again; rewritten in canonical order
at the end). ``cause_table`` / ``check_cause_table`` are the "failures by cause" tables
beside the paper's "failures by check"; the figure is ``figures.failure_causes``.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable
from contextlib import closing
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from ffinit_core.eval.engine import Engine, LocalEngine
from ffinit_core.eval.protocol import AttemptRecord
from ffinit_core.io.atomic import write_text_atomic
from ffinit_core.methods import label as method_label

EXPLANATIONS = "explanations.jsonl"
#: Columns of the cause table: the single causes, then the rest.
CAUSES = ("model", "biases", "noise", "samples", "ransac", "motion")
OTHER = ("two causes", "unexplained", "not attributable")
#: Causes that are the IMU's (the "model vs IMU" count).
IMU_CAUSES = ("biases", "noise", "biases+noise")


@dataclass(frozen=True)
class ExplainUnit:
    """One failed attempt to explain."""

    seq: str
    method: str
    sweep: str
    t_new_ns: int

    def key(self) -> tuple[str, str, str, int]:
        return (self.seq, self.method, self.sweep, self.t_new_ns)


def cause_column(cause: str) -> str:
    """The table column of an explanation's cause."""
    if cause in CAUSES:
        return cause
    if "+" in cause:
        return "two causes"
    return "unexplained" if cause == "unexplained" else "not attributable"


def plan(attempts: list[AttemptRecord], limit: int | None = None) -> list[ExplainUnit]:
    """The failed attempts, per (sequence, method, sweep) in row order; with ``limit``,
    that many evenly spaced ones of each group (all when fewer)."""
    groups: dict[tuple, list[AttemptRecord]] = {}
    for a in attempts:
        if not a.success:
            groups.setdefault((a.seq, a.method, a.sweep), []).append(a)
    units = []
    for (seq, method, sweep), recs in groups.items():
        if limit is not None and len(recs) > limit:
            pick = np.unique(np.linspace(0, len(recs) - 1, limit).round().astype(int))
            recs = [recs[i] for i in pick]
        units += [ExplainUnit(seq, method, sweep, int(r.t_new_ns)) for r in recs]
    return units


def explain_unit(source: Any, unit: ExplainUnit) -> dict:
    """The explanation of one failed attempt, as a plain dict (runs in a worker process)."""
    from ffinit_core.explain import explain_attempt

    session = source.session(unit.seq)
    cfg = source.config(unit.seq, unit.method)
    # jobs=1: the run parallelises over attempts (--jobs, the engine's processes); a pool of
    # substitutions inside each of them would only oversubscribe the cores
    e = explain_attempt(session, unit.t_new_ns, cfg, jobs=1).to_dict()
    return {"seq": unit.seq, "sweep": unit.sweep, "t_new_key": unit.t_new_ns, **{
        k: v for k, v in e.items() if k != "seq"}}  # fmt: skip


def _row_key(row: dict) -> tuple[str, str, str, int]:
    return (row["seq"], row["method"], row["sweep"], int(row["t_new_key"]))


def read_explanations(path: Path) -> dict[tuple, dict]:
    """The explanations of a previous (maybe interrupted) run, by attempt key."""
    out: dict[tuple, dict] = {}
    if not path.is_file():
        return out
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
            out[_row_key(row)] = row
        except (ValueError, KeyError):
            continue  # a line cut by an interruption
    return out


def explain_failures(
    out_dir: Path,
    attempts: list[AttemptRecord],
    source: Any,
    *,
    limit: int | None = None,
    engine: Engine | None = None,
    progress: bool = True,
    on_row: Callable[[dict], None] | None = None,
) -> list[dict]:
    """Explain the failed attempts (module doc); returns the rows in canonical order."""
    from tqdm import tqdm

    path = Path(out_dir) / EXPLANATIONS
    units = plan(attempts, limit)
    done = read_explanations(path)
    todo = [u for u in units if u.key() not in done]
    engine = engine or LocalEngine(1)
    bar = tqdm(total=len(units), initial=len(units) - len(todo), unit="attempt",
               desc=f"ffinit-eval --explain [{engine.describe()}]",
               disable=not progress)  # fmt: skip
    work = partial(explain_unit, source)
    try:
        with open(path, "a") as log, closing(engine.map(work, todo)) as results:
            for unit, row in results:
                done[unit.key()] = row
                log.write(json.dumps(row, default=float) + "\n")
                log.flush()
                if on_row is not None:
                    on_row(row)
                bar.set_postfix_str(f"{unit.seq} {unit.method}: {row['cause']}")
                bar.update(1)
    finally:
        bar.close()
    rows = [done[u.key()] for u in units if u.key() in done]
    text = "".join(json.dumps(r, default=float) + "\n" for r in rows)
    write_text_atomic(path, text)
    return rows


def cause_counts(rows: list[dict], method: str) -> Counter:
    return Counter(cause_column(r["cause"]) for r in rows if r["method"] == method)


def cause_table(rows: list[dict], methods: list[str]) -> str:
    """Failed attempts explained per cause column, per method, and model vs IMU."""
    cols = (*CAUSES, *OTHER)
    lines = ["| method | explained | " + " | ".join(cols) + " | model / IMU |"]
    lines.append("|" + "---|" * (len(cols) + 3))
    for m in methods:
        mine = [r for r in rows if r["method"] == m]
        c = cause_counts(rows, m)
        imu = sum(r["cause"] in IMU_CAUSES for r in mine)
        model = sum(r["cause"] == "model" for r in mine)
        cells = " | ".join(str(c.get(k, 0)) for k in cols)
        lines.append(f"| {method_label(m)} | {len(mine)} | {cells} | {model} / {imu} |")
    return "\n".join(lines)


def check_cause_table(rows: list[dict], methods: list[str]) -> str:
    """Failures by check and cause: which cause each failing check had."""
    lines = ["| method | failing check | attempts | causes |", "|---|---|---|---|"]
    for m in methods:
        by_reason: dict[str, Counter] = {}
        for r in rows:
            if r["method"] == m:
                reason = r["original"]["reason"] or "(success)"
                by_reason.setdefault(reason, Counter())[r["cause"]] += 1
        for reason, c in sorted(by_reason.items(), key=lambda kv: -sum(kv[1].values())):
            causes = ", ".join(f"{k} ×{v}" for k, v in c.most_common())
            lines.append(f"| {method_label(m)} | {reason} | {sum(c.values())} | {causes} |")
    return "\n".join(lines)


def causes_markdown(rows: list[dict], methods: list[str], limit: int | None = None) -> str:
    """The section "Failure causes" of summary.md (also written alone as causes.md)."""
    sample = "" if limit is None else f" (at most {limit} per sequence and method, evenly spaced)"
    mean_ms = [r["time_ms"] for r in rows if r.get("time_ms") is not None]
    timing = f" Mean explanation time {np.mean(mean_ms) / 1e3:.1f} s." if mean_ms else ""
    return "\n".join([
        "## Failure causes (failed attempts by cause, ffinit_core.explain)",
        "",
        f"Every failed attempt{sample} re-run with each ingredient ideal in turn "
        "(docs/explain.md); the cause is the smallest set of substitutions that makes it "
        f"succeed.{timing}",
        "",
        cause_table(rows, methods),
        "",
        check_cause_table(rows, methods),
    ]) + "\n"  # fmt: skip
