"""attempts.csv written incrementally and safely, so an interrupted run can resume.

Every segment of one (seq, method, sweep) is appended in a single write followed by fsync;
each row carries ``attempt`` and ``attempts_in_segment``. On resume a unit counts as finished
only when all of its rows 0..n-1 are present; rows of an unfinished unit (a write cut short)
and a torn last line are dropped by rewriting the file atomically before appending again.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Iterable
from pathlib import Path

from ffinit_core.errors import DataError
from ffinit_core.eval.protocol import AttemptRecord
from ffinit_core.io.atomic import write_text_atomic

UnitKey = tuple[str, str, str, int]  # seq, method, sweep, segment


def unit_key(rec: AttemptRecord) -> UnitKey:
    return (rec.seq, rec.method, rec.sweep, rec.segment)


def rows_to_csv(records: Iterable[AttemptRecord], header: bool) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=AttemptRecord.columns(), lineterminator="\n")
    if header:
        writer.writeheader()
    for rec in records:
        writer.writerow(rec.to_row())
    return buf.getvalue()


def read_attempts(path: Path) -> list[AttemptRecord]:
    """Every complete row of an attempts.csv (a torn last line is ignored)."""
    text = path.read_text()
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]  # the last line was cut short
    reader = csv.DictReader(io.StringIO(text))
    if reader.fieldnames is None:
        return []
    if list(reader.fieldnames) not in AttemptRecord.headers():
        raise DataError(path, 1, "the attempts.csv header " + ",".join(AttemptRecord.columns()))
    out = []
    for line, row in enumerate(reader, start=2):
        try:
            out.append(AttemptRecord.from_row(row))
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(path, line, "an attempts.csv row", str(exc)) from exc
    return out


def complete_units(records: list[AttemptRecord]) -> dict[UnitKey, list[AttemptRecord]]:
    """Units whose rows 0..n-1 are all present (n = attempts_in_segment)."""
    groups: dict[UnitKey, list[AttemptRecord]] = {}
    for rec in records:
        groups.setdefault(unit_key(rec), []).append(rec)
    done = {}
    for key, recs in groups.items():
        n = recs[0].attempts_in_segment
        if sorted(r.attempt for r in recs) == list(range(n)) and all(
            r.attempts_in_segment == n for r in recs
        ):
            done[key] = sorted(recs, key=lambda r: r.attempt)
    return done


class AttemptLog:
    """The append-only attempts.csv of one protocol run."""

    def __init__(self, path: Path | str):
        self.path = Path(path)
        self.done: dict[UnitKey, list[AttemptRecord]] = {}
        if self.path.exists() and self.path.stat().st_size > 0:
            self.done = complete_units(read_attempts(self.path))
        # Start clean: header plus the finished units only (atomic rewrite).
        kept = [r for recs in self.done.values() for r in recs]
        write_text_atomic(self.path, rows_to_csv(kept, header=True))

    def append(self, records: list[AttemptRecord]) -> None:
        """Append finished row groups in one write, flushed to disk before returning."""
        if not records:
            return
        text = rows_to_csv(records, header=False)
        with open(self.path, "a", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        groups: dict[UnitKey, list[AttemptRecord]] = {}
        for rec in records:
            groups.setdefault(unit_key(rec), []).append(rec)
        self.done.update(groups)

    def finalize(self, order: list[UnitKey]) -> list[AttemptRecord]:
        """Rewrite the file atomically in canonical unit order (jobs-independent)."""
        rank = {key: i for i, key in enumerate(order)}
        keys = sorted(self.done, key=lambda k: (rank.get(k, len(rank)), k))
        records = [r for k in keys for r in self.done[k]]
        write_text_atomic(self.path, rows_to_csv(records, header=True))
        return records
