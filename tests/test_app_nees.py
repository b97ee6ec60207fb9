"""The panel shows an attempt's NEES beside its checks (issue 25): the core's numbers.

On the room1 sample a Dong-Si attempt that initializes gets the NEES of its newest state
against the sequence's truth in its outcome (computed by ffinit_core.eval.consistency, the
app only displays it), and the checks block carries the same four values; a block above
its χ²(95 %) bound is shown in red. A sequence without truth shows nothing and raises
nothing.
"""

from __future__ import annotations

import re

from app.check_table import nees_html
from app.worker import run_request
from ffinit_core.eval.consistency import DOF, nees, newest_truth
from ffinit_core.session import open_session


def test_the_panel_shows_the_cores_nees_of_a_successful_attempt():
    """Plumbing: the outcome holds the core function's values and the HTML shows them (the
    values themselves are tested against E[NEES] = dof in test_consistency.py)."""
    session = open_session("room1")
    runs = (run_request(session, i, {"method": "dongsi"}) for i in range(150, 400, 25))
    out = next(o for o in runs if o.result is not None and o.result.success)
    want = nees(out.result, newest_truth(session.sequence, out.result.t_new_ns))
    assert set(out.nees) == set(DOF) and out.nees == want
    shown = dict(re.findall(r'data-block="(\w+)" data-nees="([^"]+)"', nees_html(out.nees)))
    assert {k: float(v) for k, v in shown.items()} == {
        k: float(f"{v:.6g}") for k, v in want.items()
    }


def test_a_block_over_its_bound_is_red_and_no_truth_shows_nothing():
    html = nees_html({"gravity": 50.0, "velocity": 1.0, "b_g": 3.0, "b_a": 0.5})
    rows = dict(re.findall(r'data-block="(\w+)"[^>]*style="([^"]*)"', html))
    assert "d62728" in rows["gravity"] and rows["velocity"] == rows["b_a"] == ""
    assert nees_html(None) == ""
