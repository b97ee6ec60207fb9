"""Sequence overview: the current configuration on every window, one outcome per window.

This is how a user finds *where* and *why* a sequence fails: a strip along the sequence
coloured by outcome (success, obs, lin, nl, cov, error) and the gravity error curve.
``OverviewJob`` runs one window per ``step()`` so the worker can interleave it with the
user's requests (they always go first); ``run_overview`` runs it to the end.
"""

from __future__ import annotations

import hashlib
import html
import json
import threading
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ffinit_core.init.records import InitResult
from ffinit_core.methods.base import CancelToken

OUTCOMES = ("success", "obs", "lin", "nl", "cov", "error")
OUTCOME_COLORS = {
    "success": "#2ca02c",
    "obs": "#9e9e9e",
    "lin": "#ff7f0e",
    "nl": "#d62728",
    "cov": "#9467bd",
    "error": "#000000",
    "cancelled": "#607d8b",
}


@dataclass(frozen=True)
class OverviewEntry:
    """One window: its index, newest frame time, outcome, reason, gravity error (deg) and the
    id of the configuration it ran with (``config_id``)."""

    window_index: int
    t_new_ns: int
    outcome: str
    reason: str
    gravity_deg: float | None
    config_id: str = ""


def config_id(options: dict[str, Any]) -> str:
    """8 hex digits naming a configuration (every option by its table name): overview runs
    of different options never share a Rerun entity, so a saved recording keeps them apart."""
    text = json.dumps({k: options[k] for k in sorted(options)}, sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:8]


def outcome_of(result: InitResult) -> str:
    """success, or the failure category."""
    if result.success or result.failure is None:
        return "success"
    category = result.failure.category
    return category if category in OUTCOMES or category == "cancelled" else "error"


def gravity_error(result: InitResult) -> float | None:
    """Refined gravity error when the refinement ran, else the linear one (degrees)."""
    errors = result.errors or {}
    for key in ("gravity_deg_refined", "gravity_deg_linear"):
        value = errors.get(key)
        if value is not None and np.isfinite(value):
            return float(value)
    return None


def entry_of(
    window_index: int, t_new_ns: int, result: InitResult, config: str = ""
) -> OverviewEntry:
    reason = "ok" if result.failure is None else result.failure.reason
    return OverviewEntry(
        window_index, int(t_new_ns), outcome_of(result), reason, gravity_error(result), config
    )


def counts(entries: list[OverviewEntry]) -> dict[str, int]:
    """Windows per outcome (every outcome present, zeros included)."""
    c = Counter(e.outcome for e in entries)
    return {k: int(c.get(k, 0)) for k in OUTCOMES}


@dataclass
class OverviewJob:
    """The overview of one configuration; ``step()`` runs the next window.

    session: the ffinit_core.session.InitializerSession the panel runs on;
    sink: optional RerunSink receiving each entry on ``sensor_time`` under ``config_id``.
    ``cancel()`` ends the job and stops its running step at the step's next checkpoint (a
    parameter change must not wait for a slow window of the old configuration);
    ``interrupt()`` stops the running step only (a user's request goes first), and the
    window is run again by the next step.
    """

    session: Any
    params: dict[str, Any]
    sink: Any = None
    entries: list[OverviewEntry] = field(default_factory=list)
    cancelled: bool = False
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _step: CancelToken = field(default_factory=CancelToken)

    def __post_init__(self) -> None:
        self.config = self.session.config(self.params)
        self.ends = self.session.attempt_times(self.config.window.window_s)
        self.config_id = config_id(self.config.to_dict())
        if self.sink is not None and hasattr(self.sink, "log_overview_config"):
            self.sink.log_overview_config(self.config_id, self.config.to_dict())

    def cancel(self) -> None:
        self.cancelled = True
        self._step.cancel("the overview was restarted")

    def interrupt(self) -> None:
        self._step.cancel("a request came first")

    @property
    def total(self) -> int:
        return int(len(self.ends))

    @property
    def done(self) -> bool:
        return self.cancelled or len(self.entries) >= self.total

    def step(self) -> bool:
        """Run the next window; False when nothing is left."""
        if self.done:
            return False
        k = len(self.entries)
        t_new = int(self.ends[k])
        self._step = token = CancelToken()
        if self.cancelled:  # cancelled between the check above and the new token
            return False
        result = self.session.attempt(t_new, self.config, cancel=token)
        if token.cancelled:  # interrupted or cancelled: nothing to keep from this window
            return not self.cancelled
        entry = entry_of(k, t_new, result, self.config_id)
        with self._lock:
            if self.cancelled:
                return False
            self.entries.append(entry)
        if self.sink is not None:
            self.sink.log_overview_entry(
                t_new, entry.outcome, entry.reason, entry.gravity_deg, self.config_id
            )
        return not self.done

    def snapshot(self) -> list[OverviewEntry]:
        with self._lock:
            return list(self.entries)


def run_overview(session: Any, params: dict[str, Any], sink: Any = None) -> list[OverviewEntry]:
    """Every window of the sequence with one configuration, synchronously."""
    job = OverviewJob(session, params, sink)
    while job.step():
        pass
    return job.snapshot()


def strip_html(entries: list[OverviewEntry], total: int, current: int | None = None) -> str:
    """The outcome strip and the gravity error curve as inline SVG (for gui.add_html)."""
    width, strip_h, curve_h = 300.0, 18.0, 60.0
    n = max(total, 1)
    cell = width / n
    parts = [
        f'<div id="ffinit-overview" data-windows="{total}" data-done="{len(entries)}">',
        f'<svg width="100%" viewBox="0 0 {width:.0f} {strip_h + curve_h + 4:.0f}" '
        'preserveAspectRatio="none" style="background:#f4f4f4">',
    ]
    for e in entries:
        color = OUTCOME_COLORS.get(e.outcome, "#000")
        title = html.escape(f"window {e.window_index}: {e.outcome} ({e.reason})")
        parts.append(
            f'<rect x="{e.window_index * cell:.2f}" y="0" width="{max(cell, 0.6):.2f}" '
            f'height="{strip_h:.0f}" fill="{color}"><title>{title}</title></rect>'
        )
    if current is not None:
        parts.append(
            f'<rect x="{current * cell:.2f}" y="0" width="{max(cell, 1.2):.2f}" '
            f'height="{strip_h + curve_h:.0f}" fill="none" stroke="#1565c0" stroke-width="1.2"/>'
        )
    errs = [(e.window_index, e.gravity_deg) for e in entries if e.gravity_deg is not None]
    if errs:
        top = max(5.0, max(v for _, v in errs))
        pts = " ".join(
            f"{(i + 0.5) * cell:.2f},{strip_h + 2 + curve_h * (1 - min(v, top) / top):.2f}"
            for i, v in errs
        )
        parts.append(f'<polyline points="{pts}" fill="none" stroke="#1565c0" stroke-width="0.8"/>')
        parts.append(
            f'<text x="2" y="{strip_h + 10:.0f}" font-size="8" fill="#333">'
            f"gravity error, top {top:.1f}°</text>"
        )
    parts.append("</svg>")
    c = counts(entries)
    legend = " ".join(
        f'<span style="color:{OUTCOME_COLORS[k]}">■</span>{k} {c[k]}' for k in OUTCOMES
    )
    parts.append(f'<div style="font-size:0.8em">{legend} — {len(entries)}/{total} windows</div>')
    parts.append("</div>")
    return "".join(parts)
