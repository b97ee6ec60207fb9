"""The debugger's "why?": an explanation of the current window, shaped for the panel.

Plain functions the panel (and the lead's Rerun wiring) call; nothing here imports viser or
rerun. ``run_explain`` explains the attempt of a window with the panel's options (never
raises: a bad option or a bug is the outcome's ``error``); ``table_rows`` are the rows of
the table under the status (``table_html``: the same as HTML); ``tooltip`` is the verdict
for the outcome strip; ``entity_name`` names a substituted attempt's own Rerun entity
(``why/<name>``), so a user flips between the original and e.g. ``why/the_true_biases``.
``observers_for(label)`` is where a sink per substituted attempt plugs in.
"""

from __future__ import annotations

import html
import logging
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from ffinit_core.explain import Explanation, explain_attempt
from ffinit_core.session import InitializerSession

log = logging.getLogger(__name__)
#: Cores from which the panel's why? runs its substitutions in worker processes.
PARALLEL_FROM_CORES = 4


@dataclass
class ExplainOutcome:
    window_index: int
    t_new_ns: int
    explanation: Explanation | None
    error: str | None = None
    elapsed_ms: float = 0.0


def run_explain(
    session: InitializerSession,
    window_index: int,
    params: dict[str, Any],
    *,
    original: Any = None,
    observers_for: Callable[[str], Sequence[Any]] | None = None,
    jobs: int | None = None,
) -> ExplainOutcome:
    """Explain the attempt at ``window_index`` with option overrides ``params`` (the panel's);
    ``original``: its InitResult when the panel already has it (saves one attempt); jobs:
    worker processes for the substituted attempts (1: in this process; None: the cores
    from PARALLEL_FROM_CORES on, else 1: the serial path already keeps ~1.4 cores busy,
    so on 2 cores two workers gained 0.85-1.02x, docs/explain.md). The caller's thread
    waits for them (the panel's worker thread, never its UI thread)."""
    start = time.perf_counter()
    if jobs is None:
        from ffinit_core.session_pool import default_jobs

        cores = default_jobs()
        jobs = cores if cores >= PARALLEL_FROM_CORES else 1
    try:
        config = session.config(params)
        t_new_ns = session.t_new_at(window_index, config.window.window_s)
    except Exception as exc:  # noqa: BLE001 - a bad parameter is shown, not raised
        return ExplainOutcome(window_index, 0, None, f"{exc}")
    try:
        e = explain_attempt(
            session, t_new_ns, config, original=original, observers_for=observers_for,
            jobs=jobs,
        )  # fmt: skip
    except Exception as exc:  # noqa: BLE001 - a bug is shown, the app goes on
        log.exception("the explanation at %d raised", t_new_ns)
        return ExplainOutcome(window_index, t_new_ns, None, f"{type(exc).__name__}: {exc}")
    return ExplainOutcome(window_index, t_new_ns, e, None, 1e3 * (time.perf_counter() - start))


def table_rows(e: Explanation) -> list[dict[str, Any]]:
    """One row per attempt (original, then each substitution), then the not-possible ones:
    attempt, outcome (success / failing check), measured, threshold, gravity (deg), change."""
    g0 = e.original.gravity_deg
    rows = []
    for label, o in [("original", e.original)] + [(t.label, t.outcome) for t in e.trials]:
        g = o.gravity_deg
        rows.append({
            "attempt": label,
            "outcome": "success" if o.success else o.reason,
            "measured": o.measured,
            "threshold": o.threshold,
            "gravity_deg": g,
            "change_deg": None if label == "original" or g is None or g0 is None else g - g0,
        })  # fmt: skip
    for n in e.not_possible:
        rows.append({"attempt": n["label"], "outcome": f"not possible: {n['why']}",
                     "measured": None, "threshold": None, "gravity_deg": None,
                     "change_deg": None})  # fmt: skip
    return rows


def table_html(e: Explanation) -> str:
    """The table under the status as HTML (``gui.add_html``): attempt, outcome, measured /
    threshold, gravity and its change; the verdict last. id ``ffinit-why`` for the tests."""

    def num(x: Any, fmt: str = ".3g") -> str:
        return "–" if x is None else format(x, fmt)

    head = "".join(f"<th>{h}</th>" for h in ("attempt", "outcome", "measured / threshold",
                                               "gravity (°)", "change (°)"))  # fmt: skip
    body = []
    for r in table_rows(e):
        mt = "" if r["measured"] is None else f"{num(r['measured'])} / {num(r['threshold'])}"
        change = "" if r["change_deg"] is None else format(r["change_deg"], "+.2f")
        cells = (r["attempt"], r["outcome"], mt, num(r["gravity_deg"], ".2f"), change)
        body.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in cells) + "</tr>")
    return (
        f'<div id="ffinit-why" data-cause="{html.escape(e.cause)}">'
        f'<table style="font-size:0.8em"><tr>{head}</tr>{"".join(body)}</table>'
        f"<p><b>why?</b> {html.escape(e.verdict)}</p></div>"
    )


def tooltip(e: Explanation) -> str:
    """The verdict, for the outcome strip's tooltip."""
    return f"why? {e.verdict}"


def entity_name(label: str) -> str:
    """``why/<slug>`` of a substituted attempt (``the true biases`` -> ``why/the_true_biases``)."""
    slug = re.sub(r"[^0-9a-zA-Z]+", "_", label).strip("_").lower() or "attempt"
    return f"why/{slug}"


class WhyRecorder:
    """observers_for of a "why?" (explain_view.run_explain): opens one Rerun attempt per
    substituted attempt and closes the previous one; ``close()`` ends the last."""

    def __init__(self, panel: Any, t_new_ns: int, params: dict[str, Any]):
        self.panel, self.t_new_ns, self.params = panel, int(t_new_ns), params
        self.open = False

    def __call__(self, label: str) -> tuple[Any, ...]:
        sink = self.panel.sink
        self.close()
        attempt = self.panel.next_attempt_index()
        sink.begin_attempt(attempt, self.t_new_ns, {**self.params, "why": label})
        self.open = True
        return (sink,)

    def close(self) -> None:
        if self.open:
            self.panel.sink.end_attempt()
            self.open = False
