"""benchmarks/reproduce_paper.py's table logic (benchmarks/reproduce/) on a hand-made
evaluation output.

Four segments of one method written as segments.csv by the evaluation's own writer and read
back as reproduce_paper.py reads a finished run: three initialized (T_tot 0.5 / 1.0 / 1.5 s,
linear gravity 2 / 3 / 4 deg), one not. By hand: SR_init = 3/4 = 75 %, T_tot 1.0 s, gravity
3.0 deg; against the paper's 94.7 % and 3.57 deg the ratios are 0.79 and 0.84 (the SR is
marked ° as SR_init: these segments were not tracked). The paper's
cells parse as printed (pairs, "-", check marks). The reproduction itself is a benchmark.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path

from ffinit_core.eval.protocol import SegmentOutcome
from ffinit_core.eval.report import read_segments, segments_csv

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def _load(name: str):
    sys.path.insert(0, str(BENCH))
    try:
        spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod  # dataclasses look their module up while being built
        spec.loader.exec_module(mod)
        return mod
    finally:
        sys.path.remove(str(BENCH))


def _package(name: str):
    """benchmarks/reproduce/<name>.py (the package imports its modules by top-level name)."""
    sys.path.insert(0, str(BENCH))
    try:
        return importlib.import_module(f"reproduce.{name}")
    finally:
        sys.path.remove(str(BENCH))


def test_paper_cells_and_ratios_from_a_hand_made_segments_csv(tmp_path):
    statistics, cells = _package("statistics"), _package("cells")
    tables = _load("paper_tables")
    assert tables.parse_cell("3.22/0.067") == (3.22, 0.067)
    assert tables.parse_cell("-") == (None,)
    assert tables.parse_cell("✓") is True and tables.parse_cell("✗") is False
    assert tables.PAPER["tab:tumvi_summary"].cell("SR", "Ours (FF)") == "94.7"

    def seg(k, ok, T=None, g=None, v=None):
        return SegmentOutcome("twin_room1", "ff", "", k, 10.0 * k, 10.0 * k + 10, 190, 1, ok,
                              None, T, gravity_deg_linear=g, velocity_mps_linear=v)  # fmt: skip

    rows = [seg(0, True, 0.5, 2.0, 0.2), seg(1, True, 1.0, 3.0, 0.3), seg(2, False),
            seg(3, True, 1.5, -4.0, 0.4)]  # fmt: skip
    (tmp_path / "segments.csv").write_text(segments_csv(rows))
    st = statistics.stats(read_segments(tmp_path / "segments.csv"))
    assert st.segments == 4 and st.initialized == 3
    assert abs(st.sr_init - 75.0) < 1e-12 and abs(st.T_tot - 1.0) < 1e-12
    assert abs(st.grav_lin - 3.0) < 1e-12 and abs(st.vel_lin - 0.3) < 1e-12

    assert cells.format_cell("94.7", st.sr) == "94.7 → 75.0° (0.79)"  # °: SR_init, untracked
    pair = cells.format_cell("3.57/0.33", (st.grav_lin, st.vel_lin), calibrated=True)
    assert pair == "‡ 3.57/0.33 → 3.00/0.30 (0.84/0.91)"
    assert cells.format_cell("1.25/0.021", (None, 0.042)) == "1.25/0.021 → –/0.042 (–/2.00)"
    assert cells.format_cell("✓", False) == "✓ → ✗ (differs)"
    assert cells.format_cell("2.10", None) == "2.10 → n/r"
