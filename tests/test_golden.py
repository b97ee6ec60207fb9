"""Behaviour is unchanged by refactoring: ffinit-run --json and ffinit-eval on room1 give the
numbers the code before the architecture change gave (tag ``pre-arch``; files made by
tests/data/golden/make_golden.py from the CLIs, timings dropped).

This is a regression check, not an accuracy test: the truth it holds to is the old code's
output. A change meant to alter results regenerates the files and says so in its commit.
Floats are compared to 1e-6 relative (BLAS and CPU differences between machines may move the
last digits); outcomes, failure reasons, counts and iterations exactly.
"""

from __future__ import annotations

import csv
import importlib.util
import io
import json
import math
from contextlib import redirect_stdout
from pathlib import Path

import pytest

GOLDEN = Path(__file__).resolve().parent / "data" / "golden"
_spec = importlib.util.spec_from_file_location("make_golden", GOLDEN / "make_golden.py")
_golden = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_golden)
EVALS, METHODS, TIMES, TIMING_COLUMNS = (
    _golden.EVALS,
    _golden.METHODS,
    _golden.TIMES,
    _golden.TIMING_COLUMNS,
)
REL = 1e-6


def _same(a, b, where: str) -> None:
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{where}: keys {set(a) ^ set(b)}"
        for k in a:
            _same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), f"{where}: lengths differ"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and not isinstance(b, bool) and isinstance(b, int | float):
        assert math.isclose(a, b, rel_tol=REL, abs_tol=1e-9), f"{where}: {a} != {b}"
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def _run_json(method: str, t: float) -> dict:
    from app.cli_run import main

    buf = io.StringIO()
    with redirect_stdout(buf):
        code = main(["--seq", "room1", "--t", str(t), "--method", method, "--json"])
    assert code in (0, 1)
    out = json.loads(buf.getvalue())
    out.pop("timing_ms", None)
    # issue 15 added every acceptance check to --json; the golden files predate it and stay
    # as they are (the checks' numbers are the result's own: tests/test_checks.py)
    out.pop("checks", None)
    return out


def test_run_json_unchanged():
    golden = json.loads((GOLDEN / "run_room1.json").read_text())
    assert [(g["method"], g["t"]) for g in golden] == [(m, t) for m in METHODS for t in TIMES]
    for g in golden:
        _same(g["out"], _run_json(g["method"], g["t"]), f"{g['method']}@{g['t']}")


def _rows(path: Path) -> list[dict]:
    with path.open(newline="") as f:
        return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in csv.DictReader(f)]


def _cells_same(a: str, b: str, where: str) -> None:
    try:
        x, y = float(a), float(b)
    except ValueError:
        assert a == b, f"{where}: {a!r} != {b!r}"
        return
    assert math.isclose(x, y, rel_tol=REL, abs_tol=1e-9), f"{where}: {a} != {b}"


@pytest.mark.parametrize("tag", list(EVALS))
def test_eval_tables_unchanged(tag, tmp_path):
    from app.cli_eval import main

    args = ["--seq", "room1", "--methods", ",".join(METHODS), "--out", str(tmp_path)]
    with redirect_stdout(io.StringIO()):
        assert main([*args, "--no-progress", *EVALS[tag]]) == 0
    for name in ("attempts.csv", "segments.csv"):
        want = _rows(GOLDEN / f"eval_room1{tag}_{name}")
        got = _rows(tmp_path / name)
        assert len(got) == len(want), name
        for i, (w, g) in enumerate(zip(want, got, strict=True)):
            assert set(w) <= set(g), f"{name} row {i}: columns {set(w) - set(g)} missing"
            for k in w:
                _cells_same(w[k], g[k], f"{name} row {i} {k}")
