"""The checks of an attempt as a compact table: measured, threshold, margin, pass / fail.

One row per check in pipeline order (``InitResult.checks``). The margin is measured −
threshold in the check's unit and, relative to the threshold, how much room the check had
on its passing side; a pass with less than ``NEAR_MISS`` of room is a near miss, coloured
like a warning, so a success that almost failed shows it. The panel shows the HTML, the
Rerun sink logs the markdown (``diagnostics/checks``).
"""

from __future__ import annotations

import html
from dataclasses import dataclass

from app.evidence import fmt
from ffinit_core.init.checks import CHECKS
from ffinit_core.init.records import Check

#: A pass with less room than this (relative to the threshold) is a near miss.
NEAR_MISS = 0.10
#: Checks whose room is no measure of luck: the first window of a sequence spans exactly
#: the window length (margin = the check's 1 ms tolerance), so it is never a near miss.
NO_NEAR_MISS = {"obs.window_outside"}
TONES = {
    "fail": ("#b71c1c", "#ffebee"),
    "near": ("#8a5a00", "#fff4d6"),
    "pass": ("#1b5e20", "transparent"),
    "not reached": ("#888", "transparent"),
    "skipped": ("#aaa", "transparent"),
}
_UNITS = {"deg": "°", "m/s^2": "m/s²"}


@dataclass(frozen=True)
class Row:
    """A check as text: name, measured, relation (``>= 10°``), margin, status, tone."""

    name: str
    measured: str
    relation: str
    margin: str
    status: str
    tone: str
    note: str = ""


def tone(check: Check) -> str:
    """fail, near (a pass within NEAR_MISS of its threshold), pass, not reached, skipped."""
    if check.status != "pass":
        return check.status
    spec = CHECKS.get(check.name)
    slack = check.slack
    if (spec is not None and spec.exact) or check.name in NO_NEAR_MISS:
        return "pass"
    return "near" if slack is not None and slack < NEAR_MISS else "pass"


def row(check: Check) -> Row:
    unit = _UNITS.get(check.unit, check.unit)
    measured = fmt(check.measured, unit) if check.measured is not None else "–"
    relation = (
        f"{check.direction} {fmt(check.threshold, unit)}" if check.threshold is not None else ""
    )
    margin = ""
    if check.margin is not None and check.margin == 0:
        margin = "0 (at the threshold)"  # a strict relation fails there: 100 < 100
    elif check.margin is not None:
        sign = "+" if check.margin > 0 else ""
        margin = f"{sign}{fmt(check.margin, unit)}"
        slack = check.slack
        if slack is not None and abs(slack) != float("inf") and check.threshold:
            pct = round(100 * slack)
            margin += f" ({pct:+d} %)" if pct else f" ({'+' if slack > 0 else '−'}<1 %)"
    return Row(check.name, measured, relation, margin, check.status, tone(check), check.note)


def in_pipeline_order(checks: list[Check]) -> list[Check]:
    """The checks as evaluated, with each skipped one moved to its place in the pipeline
    (``ffinit_core.init.checks.CHECKS`` order: RANSAC off records ``lin.ransac_inliers``
    after the check that failed, yet it comes before ``lin.residual``)."""
    order = {name: k for k, name in enumerate(CHECKS)}
    out = [c for c in checks if c.status != "skipped"]
    for c in (c for c in checks if c.status == "skipped"):
        k = order.get(c.name)
        at = next((j for j, d in enumerate(out) if k is not None and order.get(d.name, -1) > k),
                  len(out))  # fmt: skip
        out.insert(at, c)
    return out


def checks_html(checks: list[Check]) -> str:
    """The table (``#ffinit-checks``; each row carries data-check, data-status, data-tone)."""
    if not checks:
        return ""
    body = []
    for c in in_pipeline_order(checks):
        r = row(c)
        fg, bg = TONES.get(r.tone, ("#000", "transparent"))
        weight = "700" if r.tone == "fail" else "400"
        style = f"color:{fg};background:{bg};font-weight:{weight}"
        if r.status in ("not reached", "skipped"):
            style += ";font-style:italic"
        name = html.escape(r.name + (f" ({r.note})" if r.note else ""))
        body.append(
            f'<tr data-check="{html.escape(r.name)}" data-status="{r.status}" '
            f'data-tone="{r.tone}" style="{style}"><td>{name}</td>'
            f"<td style='text-align:right'>{html.escape(r.measured)}</td>"
            f"<td>{html.escape(r.relation)}</td><td>{html.escape(r.margin)}</td>"
            f"<td>{html.escape(r.status)}</td></tr>"
        )
    return (
        '<table id="ffinit-checks" style="width:100%;font-size:0.75em;border-collapse:collapse">'
        "<tr style='color:#555'><th align=left>check</th><th>measured</th><th>pass if</th>"
        "<th>margin</th><th></th></tr>" + "".join(body) + "</table>"
    )


def checks_markdown(checks: list[Check]) -> str:
    """The same table in markdown (the Rerun viewer's TextDocument); fails and near misses
    in bold."""
    lines = ["| check | measured | pass if | margin | status |", "|---|---|---|---|---|"]
    for c in in_pipeline_order(checks):
        r = row(c)
        status = {"fail": "**FAIL**", "near": "pass (near miss)"}.get(r.tone, r.status)
        name = r.name + (f" ({r.note})" if r.note else "")
        if r.tone in ("fail", "near"):
            name = f"**{name}**"
        lines.append(f"| {name} | {r.measured} | {r.relation} | {r.margin} | {status} |")
    return "\n".join(lines)


def nees_html(nees: dict[str, float] | None) -> str:
    """The attempt's NEES per block beside its checks (``#ffinit-nees``): NEES, its dof and
    NEES / dof, red above χ²_dof(95 %) (a covariance too small for its error)."""
    from scipy.stats import chi2

    from ffinit_core.eval.consistency import DOF

    if not nees:
        return ""
    cells = []
    for block, value in nees.items():
        dof = DOF[block]
        bad = value > chi2.ppf(0.95, dof)
        style = "color:#d62728;font-weight:700" if bad else ""
        cells.append(
            f'<tr data-block="{block}" data-nees="{value:.6g}" style="{style}"><td>{block}</td>'
            f"<td style='text-align:right'>{value:.3g}</td><td>{dof}</td>"
            f"<td style='text-align:right'>{value / dof:.3g}</td></tr>"
        )
    return (
        '<table id="ffinit-nees" style="width:100%;font-size:0.75em;border-collapse:collapse">'
        "<tr style='color:#555'><th align=left>NEES (newest state vs truth)</th><th>NEES</th>"
        "<th>dof</th><th>/ dof</th></tr>" + "".join(cells) + "</table>"
    )
