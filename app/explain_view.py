"""The debugger's "why?": an explanation of the current window, shaped for the panel.

Plain functions the panel calls; nothing here imports viser or rerun. ``run_explain``
explains the attempt of a window with the panel's options (never raises: a bad option or a
bug is the outcome's ``error``); ``table_rows`` are the rows of the why? table (``table_html``:
the same as HTML, titled with the attempt it explains, greyed when stale); ``tooltip`` is the
verdict for the outcome strip; ``WhyRecorder`` is the ``observers_for`` that records each
substituted attempt on the Rerun sink's ``why`` timeline.
"""

from __future__ import annotations

import html
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from ffinit_core.explain import Explanation, explain_attempt
from ffinit_core.explain.verdict import fixes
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


#: The errors the why? table shows, each with its change from the original: key of
#: ``Outcome.errors`` (refined, else linear), header, unit, format.
ERROR_COLUMNS = (
    ("gravity_deg", "gravity", "°", ".2f"),
    ("velocity_mps", "velocity", "m/s", ".3f"),
    ("scale_pct", "scale", "%", ".1f"),
)


def headline(o: Any, key: str) -> float | None:
    """An outcome's error ``key`` (gravity_deg, velocity_mps, scale_pct): refined, else
    linear (the verdict's headline, ``Outcome.gravity_deg``)."""
    value = o.errors.get(f"{key}_refined")
    return o.errors.get(f"{key}_linear") if value is None else value


@dataclass(frozen=True)
class WhyLabel:
    """Which attempt a why? explains: its number, window and time (the table's title)."""

    attempt: int
    window_index: int
    t_s: float

    def text(self) -> str:
        return f"attempt {self.attempt} · window {self.window_index} · t = {self.t_s:.2f} s"


def table_rows(e: Explanation) -> list[dict[str, Any]]:
    """One row per attempt (original, then each substitution), then the not-possible ones:
    attempt, outcome (success / failing check), measured, threshold, each error of
    ERROR_COLUMNS with its change from the original (``change_deg``, ``change_mps``,
    ``change_pct``), and ``fix``: on a failure, whether the substitution fixes it (the checks
    pass and the gravity error falls: ``verdict.fixes``), else None."""
    base = e.original
    rows = []
    for label, o, trial in [("original", base, None)] + [(t.label, t.outcome, t) for t in e.trials]:
        row = {
            "attempt": label,
            "outcome": "success" if o.success else o.reason,
            "measured": o.measured,
            "threshold": o.threshold,
            "fix": None if trial is None or base.success else fixes(base, trial),
        }
        for key, _, unit, _ in ERROR_COLUMNS:
            value, value0 = headline(o, key), headline(base, key)
            row[key] = value
            change = None if trial is None or value is None or value0 is None else value - value0
            row[f"change_{_UNIT_KEY[unit]}"] = change
        rows.append(row)
    for n in e.not_possible:
        row = {"attempt": n["label"], "outcome": f"not possible: {n['why']}", "measured": None,
               "threshold": None, "fix": None}  # fmt: skip
        for key, _, unit, _ in ERROR_COLUMNS:
            row[key] = row[f"change_{_UNIT_KEY[unit]}"] = None
        rows.append(row)
    return rows


_UNIT_KEY = {"°": "deg", "m/s": "mps", "%": "pct"}


def table_html(e: Explanation, label: WhyLabel | None = None, stale: str = "") -> str:
    """The why? block (``gui.add_html``; id ``ffinit-why``, ``data-attempt`` /
    ``data-window`` / ``data-stale`` for the tests): a collapsible section titled with the
    attempt it explains and its verdict, the table (outcome, measured / threshold, gravity,
    velocity and scale with their changes, whether it is a fix; a ``ffinit-wide`` block: it
    scrolls sideways in the panel, app/panel_html.PANEL_CSS). ``stale``: why the panel no
    longer shows that attempt; the block is then greyed and says so."""

    def num(x: Any, fmt: str = ".3g") -> str:
        return "–" if x is None else format(x, fmt)

    heads = ["attempt", "outcome", "measured / threshold"]
    heads += [f"{name} ({unit})" for _, name, unit, _ in ERROR_COLUMNS] + ["fix"]
    head = "".join(f"<th>{h}</th>" for h in heads)
    body = []
    for r in table_rows(e):
        mt = "" if r["measured"] is None else f"{num(r['measured'])} / {num(r['threshold'])}"
        cells = [r["attempt"], r["outcome"], mt]
        for key, _, unit, fmt in ERROR_COLUMNS:
            change = r[f"change_{_UNIT_KEY[unit]}"]
            text = num(r[key], fmt)
            if change is not None:
                text += f" ({change:+{fmt}})"
            cells.append(text)
        cells.append({True: "yes", False: "no", None: ""}[r["fix"]])
        body.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in cells) + "</tr>")
    title = "why?" + (f" · {label.text()}" if label is not None else "")
    attrs = f'data-cause="{html.escape(e.cause)}" data-stale="{int(bool(stale))}"'
    if label is not None:
        attrs += f' data-attempt="{label.attempt}" data-window="{label.window_index}"'
    style = "opacity:0.45" if stale else ""
    note = (f'<div style="color:#b71c1c;font-size:0.8em">{html.escape(stale)}</div>'
            if stale else "")  # fmt: skip
    return (
        f'<div id="ffinit-why" {attrs} style="{style}">{note}<details open>'
        f"<summary><b>{html.escape(title)}</b>: {html.escape(e.verdict)}</summary>"
        '<div class="ffinit-wide"><table style="font-size:0.75em">'
        f"<tr>{head}</tr>{''.join(body)}</table></div></details></div>"
    )


def tooltip(e: Explanation) -> str:
    """The verdict, for the outcome strip's tooltip."""
    return f"why? {e.verdict}"


class WhyRecorder:
    """observers_for of a "why?" (explain_view.run_explain): opens one substituted attempt
    on the sink's ``why`` timeline per substitution (``RerunSink.begin_why``: never the
    ``attempt`` timeline, whose cursor stays on the attempt the panel shows) and closes the
    previous one; ``close()`` ends the last. ``indices``: the why-timeline index of each."""

    def __init__(self, sink: Any, of_attempt: int, t_new_ns: int, params: dict[str, Any]):
        self.sink, self.of_attempt = sink, int(of_attempt)
        self.t_new_ns, self.params = int(t_new_ns), params
        self.open = False
        self.indices: list[int] = []

    def __call__(self, label: str) -> tuple[Any, ...]:
        self.close()
        self.indices.append(self.sink.begin_why(self.of_attempt, self.t_new_ns, self.params, label))
        self.open = True
        return (self.sink,)

    def close(self) -> None:
        if self.open:
            self.sink.end_attempt()
            self.open = False
