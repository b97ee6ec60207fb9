"""The panel's "why?": the explanation of the attempt the status shows, labelled with it.

why? explains the shown attempt (its window and options; its result is reused as the
original), on the worker thread like every attempt. The block says which attempt, window and
time it explains (app/explain_view.py ``table_html``), is greyed with the reason as soon as
anything changes (another attempt shown, a control or the window moved), and its verdict
goes into the overview strip's tooltip of that window. With the Rerun sink, each substituted
attempt is recorded on the sink's ``why`` timeline (``WhyRecorder``), never moving the
``attempt`` cursor the viewer follows. While it runs, the status' running line says so.
"""

from __future__ import annotations

import html
import time
from dataclasses import dataclass
from typing import Any

from app.explain_view import (
    ExplainOutcome,
    WhyLabel,
    WhyRecorder,
    run_explain,
    table_html,
    tooltip,
)
from app.worker import Request
from ffinit_core.options import OPTIONS

WHY_HINT = "re-run the attempt shown with each ingredient ideal (docs/explain.md)"
EMPTY = '<div id="ffinit-why" data-stale="0"></div>'


@dataclass
class WhyRun:
    """The why? running now: what it explains, since when, the substitution it is at."""

    label: WhyLabel
    started: float
    current: str = "original"


class _Recorder(WhyRecorder):
    """WhyRecorder that also tells the running line which substitution runs."""

    def __init__(self, run: WhyRun, *args: Any):
        super().__init__(*args)
        self.run = run

    def __call__(self, label: str) -> tuple[Any, ...]:
        self.run.current = label
        return super().__call__(label)


class WhyPanel:
    """why? of one VizPanel: ``request()`` (UI thread), ``run(request)`` (worker thread),
    ``stale(reason)`` when the panel changes, ``running_text()`` for the status."""

    def __init__(self, panel: Any, h_table: Any):
        self.panel = panel
        self.h_table = h_table
        self.outcome: ExplainOutcome | None = None
        self.label: WhyLabel | None = None
        self.stale_reason = ""
        self.running: WhyRun | None = None
        self.pending: WhyLabel | None = None

    def request(self) -> int | None:
        """Post why? for the attempt the status shows (None when there is none yet)."""
        shown = self.panel._shown
        if shown is None or shown.result is None:
            self.h_table.content = '<div id="ffinit-why">why? needs a finished attempt</div>'
            return None
        params = {k: v for k, v in shown.params.items() if k in OPTIONS}
        self.pending = WhyLabel(shown.attempt, shown.window_index, float(shown.result.t_new_s))
        self.h_table.content = (
            f'<div id="ffinit-why" data-stale="0">why? · {html.escape(self.pending.text())}: '
            "explaining…</div>"
        )
        return self.panel.submit(lambda rid: Request(rid, shown.window_index, params, explain=True))

    def run(self, request: Request) -> None:
        """The explanation (worker thread): reuses the shown result when it is that attempt."""
        shown, label = self.panel._shown, self.pending
        same = (shown is not None and shown.result is not None and label is not None
                and shown.attempt == label.attempt)  # fmt: skip
        if label is None:
            label = WhyLabel(-1, request.window_index, 0.0)
        self.running = run = WhyRun(label, time.perf_counter())
        recorder = self._recorder(request, run)
        try:
            out = run_explain(self.panel.session, request.window_index, request.params,
                              original=shown.result if same else None,
                              observers_for=recorder)  # fmt: skip
        finally:
            if recorder is not None:
                recorder.close()
            self.running = None
        self.outcome, self.label, self.stale_reason = out, label, ""
        if out.explanation is not None and not self._changed_since(label):
            self.panel._verdicts[int(request.window_index)] = tooltip(out.explanation)
            self.panel._draw_overview(force=True)
        self.render()
        if self._changed_since(label):
            self.stale(f"for attempt {label.attempt}; the panel now shows another")

    def _changed_since(self, label: WhyLabel) -> bool:
        shown = self.panel._shown
        return shown is None or shown.attempt != label.attempt

    def _recorder(self, request: Request, run: WhyRun) -> WhyRecorder | None:
        sink = self.panel.sink
        if sink is None or not hasattr(sink, "begin_why"):
            return None
        session = self.panel.session
        try:
            config = session.config(request.params)
            t_new = session.t_new_at(request.window_index, config.window.window_s)
        except Exception:  # noqa: BLE001 - run_explain reports the bad parameter
            return None
        params = {**config.to_dict(), "window_index": int(request.window_index)}
        return _Recorder(run, sink, run.label.attempt, t_new, params)

    def render(self) -> None:
        out = self.outcome
        if out is None:
            self.h_table.content = EMPTY
        elif out.explanation is None:
            self.h_table.content = (
                f'<div id="ffinit-why" data-stale="{int(bool(self.stale_reason))}">'
                f"why? {html.escape(str(out.error))}</div>"
            )
        else:
            self.h_table.content = table_html(out.explanation, self.label, self.stale_reason)

    def stale(self, reason: str) -> None:
        """Grey the block: it explains an attempt the panel no longer shows."""
        if self.outcome is None or self.stale_reason:
            return
        self.stale_reason = f"stale: {reason} (press why? again)"
        self.render()

    def running_text(self) -> str:
        run = self.running
        if run is None:
            return ""
        elapsed = time.perf_counter() - run.started
        return f"running why? for {run.label.text()} · {run.current} · {elapsed:.0f} s"
