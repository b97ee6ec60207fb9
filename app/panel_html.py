"""The panel's HTML blocks, built from plain results: the pinned status (``status_html``:
SUCCESS / FAILED · category / CANCELLED, the failing check with measured, threshold and
margin, the errors and timings), the tracked line, the compare table of every method, the
evidence of each check category with the regional scales, and the note on where the data
and the point maps come from (``provenance_note``). app/viser_panel.py shows them.
"""

from __future__ import annotations

import html
from typing import Any

from app.controls import model_profiles
from app.evidence import evidence_plots, fmt, fmt_ms, svg
from app.overview import OUTCOME_COLORS, outcome_of
from app.scene import METHOD_COLORS, region_scales, track_text
from app.worker import AttemptOutcome
from layouts.entities import EVIDENCE_CATEGORIES

SYNTHETIC_NOTE = (
    "**Synthetic data, emulated model.** The sequences are rendered by the simulator and the "
    "point maps come from an emulator of a feed-forward model (no real network runs here)."
)
#: The pinned block's height: a third of the panel's (the window less viser's ~100 px of
#: title and header), a longer why? scrolls inside it.
PIN_MAX = "calc(100vh / 3 - 40px)"
#: The panel's style sheet, added once (``gui.add_html``): the status folder
#: (``#ffinit-status``, Cancel, why?) sticks at the top of the scrolling panel (its
#: ancestors inside the scroll area lose their ``overflow: hidden``, which would stop a
#: sticky child from sticking); ``.ffinit-wide`` blocks (why?, compare) scroll sideways
#: inside the panel instead of widening it; viser's "Software WebGL rendering detected"
#: notice, which covered the 3D view's corner, fades out after 8 s.
PANEL_CSS = (
    "<style>"
    ".mantine-ScrollArea-viewport div:has(.mantine-Paper-root #ffinit-status)"
    "{overflow:visible !important}"
    ".mantine-ScrollArea-viewport .mantine-Paper-root:has(#ffinit-status)"
    "{position:sticky;top:0;z-index:20;background:#fff;box-shadow:0 2px 4px #0002;"
    f"max-height:{PIN_MAX};overflow-y:auto}}"
    ".ffinit-wide{contain:inline-size;overflow-x:auto}"
    ".ffinit-wide table{white-space:nowrap}"
    "@keyframes ffinit-fade{to{opacity:0;visibility:hidden}}"
    ".mantine-Notifications-root{animation:ffinit-fade 1s 8s forwards}"
    "</style>"
)
#: The headline's colour per outcome: a failure of any category reads as one (the strip's
#: grey for obs looked like a disabled control), a cancelled attempt as the user's stop.
HEADLINE_COLORS = {"obs": "#8a3b00", "cancelled": "#1a4f8b"}
#: Timed stages in pipeline order: a failed attempt stopped in the last one it timed.
STAGE_ORDER = ("window", "prediction", "sampling", "linear", "ransac", "refine", "covariance")


def provenance_note(synthetic: bool, model: str, cached: bool = False) -> str:
    """Say plainly where the data and the point maps come from.

    ``cached``: a prediction cache folder is in use, where a plain model name replays the
    cached predictions and only ``emulator:<profile>`` runs the emulator
    (ffinit_core.models.factory.make_model).
    """
    emulated = model.removeprefix("emulator:") in model_profiles() and (
        not cached or model.startswith("emulator:")
    )
    if synthetic and emulated:
        return SYNTHETIC_NOTE
    data = "Synthetic data" if synthetic else "Real data"
    pred = "emulated model" if emulated else f"model predictions replayed from the cache ({model})"
    return f"**{data}, {pred}.**"


def _verdict(outcome: AttemptOutcome) -> tuple[str, str, str, str, str]:
    """(outcome kind, colour, title, reason, message) of an outcome."""
    res = outcome.result
    if res is None:
        return "error", "#000", "ERROR", "bad request", outcome.error or ""
    if res.success:
        return "success", OUTCOME_COLORS["success"], "SUCCESS", "", ""
    f = res.failure
    kind = outcome_of(res)
    title = "CANCELLED" if kind == "cancelled" else f"FAILED · {f.category}"
    color = HEADLINE_COLORS.get(kind, OUTCOME_COLORS.get(kind, "#000"))
    message = f.message
    if f.measured is not None and f.threshold is not None:
        margin = f.measured - f.threshold
        message += (
            f" (measured {fmt(f.measured)}, threshold {fmt(f.threshold)}, "
            f"margin {'+' if margin > 0 else ''}{fmt(margin)})"
        )
    return kind, color, title, f.reason, message


def status_html(outcome: AttemptOutcome | None, running: str = "", queued: int = 0) -> str:
    """The pinned status: SUCCESS / FAILED · category / CANCELLED and the reason in large
    letters, the message with measured, threshold and margin, which attempt, window and time
    it is, what runs now, the errors (linear / refined) and per-stage timings."""
    busy = (
        f'<div id="ffinit-running" style="font-size:0.85em;color:#1565c0">{html.escape(running)}'
        f"{f' · {queued} queued' if queued else ''}</div>"
        if running or queued
        else '<div id="ffinit-running" style="font-size:0.85em;color:#888">idle</div>'
    )
    attrs = f'data-running="{int(bool(running))}" data-queued="{int(queued)}"'
    if outcome is None:
        return (
            f'<div id="ffinit-status" data-attempt="-1" {attrs}>'
            f"waiting for the first attempt…{busy}</div>"
        )
    res = outcome.result
    kind, color, title, reason, message = _verdict(outcome)
    head = f"attempt {outcome.attempt} · window {outcome.window_index}"
    if res is not None:
        head += f" · t = {res.t_new_s:.2f} s · {res.method} · {res.model}"
        head += f" · total {fmt_ms((res.timing_ms or {}).get('total'))}"
    rows = ""
    if res is not None:
        e = res.errors or {}
        for key, unit, label in (
            ("gravity_deg", "°", "gravity"),
            ("velocity_mps", "m/s", "velocity"),
            ("scale_pct", "%", "scale"),
        ):
            rows += (
                f"<span style='white-space:nowrap;margin-right:0.8em'>{label} "
                f"{fmt(e.get(key + '_linear'), unit)} / {fmt(e.get(key + '_refined'), unit)}"
                "</span> "
            )
    timing = timing_text(res) if res is not None else ""
    return (
        f'<div id="ffinit-status" data-attempt="{outcome.attempt}" '
        f'data-window="{outcome.window_index}" data-outcome="{kind}" '
        f'data-reason="{html.escape(reason)}" {attrs}>'
        f'<div style="font-size:1.7em;font-weight:800;color:{color};line-height:1.1">{title}'
        f' <span style="font-size:0.6em;font-weight:600">{html.escape(reason)}</span></div>'
        f'<div style="font-size:0.9em">{html.escape(message or "")}</div>'
        f'<div style="font-size:0.8em;color:#555">{html.escape(head)}</div>{busy}'
        f"<div style='font-size:0.8em'><span style='color:#555'>linear / refined:</span> "
        f"{rows}</div>"
        f"{track_html(outcome)}"
        f'<div style="font-size:0.75em;color:#555">{html.escape(timing)}</div></div>'
    )


def timing_text(res: Any) -> str:
    """``window 12 ms · prediction 470 ms · ... · total 560 ms``; on a failure the stage it
    stopped in says so (sc times its KLT tracking under ``refine``: ``refine 19 ms (stopped:
    obs.too_few_tracks)``, not a refinement that ran)."""
    timing = {k: v for k, v in (res.timing_ms or {}).items() if v is not None}
    stopped = None
    if res.failure is not None:
        ran = [k for k in STAGE_ORDER if k in timing]
        stopped = ran[-1] if ran else None
    parts = []
    for k, v in timing.items():
        text = f"{k} {fmt_ms(v)}"
        if k == stopped:
            text += f" (stopped: {res.failure.reason})"
        parts.append(text)
    return " · ".join(parts)


def input_note_html(note: str, kind: str) -> str:
    """The note under the controls (``#ffinit-input-note``, ``data-kind``): red for an entry
    refused (the previous value kept), dark amber for one rounded or clamped."""
    color = "#b71c1c" if kind == "invalid" else "#8a5a00"
    return (
        f'<div id="ffinit-input-note" data-kind="{html.escape(kind)}" '
        f'style="color:{color};font-weight:600;font-size:0.85em">{html.escape(note)}</div>'
    )


def track_html(outcome: AttemptOutcome) -> str:
    """The tracked line of the status (track toggle): ``tracked · Traj. ATE ...`` in green,
    the track's failure in red, or the tracker's error; "" when nothing was tracked."""
    if outcome.track is None and outcome.track_error is None:
        return ""
    if outcome.track is None:
        kind, color, text = "error", "#000", f"track error: {outcome.track_error}"
    else:
        failure = outcome.track.failure
        kind = "tracked" if failure is None else failure.reason
        color = "#2ca02c" if failure is None else "#d62728"
        text = track_text(outcome.track)
    return (
        f'<div id="ffinit-track" data-track="{html.escape(kind)}" '
        f'style="font-size:0.95em;font-weight:600;color:{color}">{html.escape(text)}</div>'
    )


def compare_html(compare: dict[str, Any] | None) -> str:
    """Every method on the window: outcome, gravity, velocity, scale, total time, and the
    check that failed (with its margin)."""
    if not compare:
        return ""
    out = [
        "<div class='ffinit-wide'><table id='ffinit-compare' "
        "style='font-size:0.75em'><tr><th>method</th>"
        "<th>outcome</th><th>gravity</th><th>velocity</th><th>scale</th><th>total</th>"
        "<th>failing check</th></tr>"
    ]
    for method, r in compare.items():
        stage = "refined" if r.refined is not None else "linear"
        e = r.errors or {}
        kind = outcome_of(r)
        failed = r.failed_check()
        if failed is not None:
            margin = failed.margin
            check = failed.name + (f" ({'+' if margin > 0 else ''}{fmt(margin)})" if margin else "")
        else:
            check = "" if r.success else (r.failure.reason if r.failure else "")
        out.append(
            f"<tr data-method='{method}'>"
            f"<td style='color:rgb{METHOD_COLORS.get(method, (0, 0, 0))}'>{method}</td>"
            f"<td style='color:{OUTCOME_COLORS.get(kind, '#000')}'>{html.escape(kind)}</td>"
            f"<td>{fmt(e.get(f'gravity_deg_{stage}'), '°')}</td>"
            f"<td>{fmt(e.get(f'velocity_mps_{stage}'), 'm/s')}</td>"
            f"<td>{fmt(e.get(f'scale_pct_{stage}'), '%')}</td>"
            f"<td>{fmt_ms((r.timing_ms or {}).get('total'))}</td>"
            f"<td>{html.escape(check)}</td></tr>"
        )
    out.append("</table></div>")
    return "".join(out)


def scales_html(result: Any) -> str:
    """The n x n regional scales as a grid with their error against the truth: readable at
    any n (the 3D labels overlap from n = 4 on)."""
    n = int((result.params or {}).get("grid", 0) or 0)
    if result.refined is None and result.linear is None or n < 1:
        return ""
    scales = region_scales(result, n)
    truth = result.truth.scale if result.truth is not None else None
    cells = []
    for ia in range(n):
        row = []
        for ib in range(n):
            j = ia * n + ib
            text = f"s{j} {fmt(scales[j])}"
            if truth:
                text += f" ({100 * (scales[j] / truth - 1):+.1f}%)"
            row.append(f"<td style='border:1px solid #ddd;padding:1px 3px'>{text}</td>")
        cells.append("<tr>" + "".join(row) + "</tr>")
    return (
        "<div style='font-size:0.7em;color:#555'>regional scales (refined, vs truth)</div>"
        f"<table id='ffinit-scales' style='font-size:0.7em;border-collapse:collapse'>"
        f"{''.join(cells)}</table>"
    )


def evidence_html(result: Any, attempt: int) -> str:
    """The evidence plots of every category; the category of the failing check is open."""
    if result is None:
        return ""
    failed = result.failed_check()
    open_cat = failed.category if failed is not None else None
    by_cat: dict[str, list[str]] = {c: [] for c in EVIDENCE_CATEGORIES}
    for plot in evidence_plots(result):
        by_cat[plot.category].append(svg(plot, f"attempt {attempt} · "))
    parts = []
    for cat in EVIDENCE_CATEGORIES:
        extra = scales_html(result) if cat == "nl" else ""
        if not by_cat[cat] and not extra:
            continue
        attr = " open" if cat == open_cat else ""
        parts.append(
            f'<details data-category="{cat}"{attr}><summary>{cat}</summary>'
            + "".join(by_cat[cat])
            + extra
            + "</details>"
        )
    return f'<div id="ffinit-evidence">{"".join(parts)}</div>'
