"""What the panel keeps of its attempts: the current one in full, the others as summaries.

A session may run thousands of attempts (scrubbing, play); one attempt's stage records weigh
~16 MB on room1 (the point maps), so only the current attempt's result, compare results and
scene are kept, and every attempt leaves a small ``AttemptSummary`` in a bounded deque. The
overview strip, the failure list and "next failure" read the overview job's entries (one per
window, app/overview.py), not this history.
"""

from __future__ import annotations

import dataclasses
import threading
from collections import deque
from dataclasses import dataclass
from typing import Any

from app.overview import entry_of

#: Summaries kept (a few hundred bytes each).
MAX_SUMMARIES = 1000


@dataclass(frozen=True)
class AttemptSummary:
    """One applied attempt: outcome (success or failure category), reason, gravity error
    (deg, refined else linear), the pipeline's total time and the request's latency (ms)."""

    attempt: int
    window_index: int
    t_new_ns: int
    outcome: str
    reason: str
    gravity_deg: float | None
    attempt_ms: float | None
    latency_ms: float


class PanelHistory:
    """The current attempt (``current``: its outcome without stage records, ``scene``) and
    the summaries of the last ``maxlen`` attempts; ``count`` of all applied so far."""

    def __init__(self, maxlen: int = MAX_SUMMARIES):
        self.summaries: deque[AttemptSummary] = deque(maxlen=maxlen)
        self.current: Any = None
        self.scene: Any = None
        self.count = 0
        self._lock = threading.Lock()

    def add(self, outcome: Any, scene: Any, latency_ms: float) -> AttemptSummary:
        """Keep ``outcome`` as the current attempt (its stage records dropped) and summarise it."""
        if getattr(outcome, "records", None):
            outcome = dataclasses.replace(outcome, records={})
        res = outcome.result
        if res is None:
            kind, reason, gravity, total = "error", outcome.error or "bad request", None, None
        else:
            entry = entry_of(outcome.window_index, outcome.t_new_ns, res)
            kind, reason, gravity = entry.outcome, entry.reason, entry.gravity_deg
            total = (res.timing_ms or {}).get("total")
        summary = AttemptSummary(
            int(outcome.attempt),
            int(outcome.window_index),
            int(outcome.t_new_ns),
            kind,
            reason,
            gravity,
            None if total is None else float(total),
            float(latency_ms),
        )
        with self._lock:
            self.current, self.scene = outcome, scene
            self.summaries.append(summary)
            self.count += 1
        return summary

    def latencies_ms(self) -> list[float]:
        with self._lock:
            return [s.latency_ms for s in self.summaries]
