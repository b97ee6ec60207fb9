"""The sequence overview of the panel: the current configuration on every window, run by
the panel's worker between requests (app/overview.py ``OverviewJob``), drawn as the outcome
strip with the failure list; "next failure" and the list jump the window slider there.

``PanelOverview`` is a part of ``VizPanel`` (app/viser_panel.py), which it extends: it uses
the panel's session, sink, worker, handles (``h_overview``, ``h_failures``, ``h_window``,
``h_overview_on``, ``h_track``) and why? verdicts.
"""

from __future__ import annotations

import time
from typing import Any

from app.overview import OverviewJob, counts, strip_html

NO_JUMP = "—"
MAX_JUMP_OPTIONS = 300


class PanelOverview:
    """The overview methods of VizPanel (see the module doc)."""

    _overview: OverviewJob | None
    _overview_drawn: float
    _verdicts: dict[int, str]
    session: Any
    sink: Any
    worker: Any

    def restart_overview(self) -> None:
        """Start the overview of the current configuration (cancels the previous one)."""
        self._verdicts = {}  # they were for the old configuration
        if self._overview is not None:
            self._overview.cancel()
        if not self.h_overview_on.value:
            self._overview = None
            self.h_overview.content = (
                '<div id="ffinit-overview" data-done="0">overview off '
                '(tick "sequence overview")</div>'
            )
            return
        try:
            self._overview = OverviewJob(
                self.session, self.params(), self.sink, track=bool(self.h_track.value)
            )
        except Exception:  # noqa: BLE001 - a bad parameter shows in the status instead
            self._overview = None
            return
        self._draw_overview(force=True)
        self.worker.wake()

    def _overview_step(self) -> bool:
        job = self._overview
        if job is None or job.done:
            return False
        more = job.step()
        self._draw_overview(force=not more)
        return more

    def _draw_overview(self, force: bool = False) -> None:
        """The strip and the failure list (at most every 0.5 s unless ``force``)."""
        job = self._overview
        if job is None or (not force and time.monotonic() - self._overview_drawn < 0.5):
            return
        self._overview_drawn = time.monotonic()
        entries = job.snapshot()
        self.h_overview.content = strip_html(
            entries, job.total, int(self.h_window.value), notes=self._verdicts
        )
        fails = [f"{e.window_index}: {e.reason}" for e in entries if e.outcome != "success"]
        options = (NO_JUMP, *fails[:MAX_JUMP_OPTIONS])
        if tuple(self.h_failures.options) != options:
            self.h_failures.options = options

    def _jump_to_selected(self) -> None:
        """The 'jump to failure' list: its entries are '<window>: <reason>'; after the jump
        the list goes back to its blank entry (a second pick of the same failure works)."""
        choice = self.h_failures.value
        if choice != NO_JUMP:
            self.h_window.value = int(choice.split(":", 1)[0])
            self.h_failures.value = NO_JUMP

    def overview_counts(self) -> dict[str, int] | None:
        return counts(self._overview.snapshot()) if self._overview is not None else None

    def jump_to_next_failure(self) -> None:
        """Move the window slider to the next window the overview found failing."""
        if self._overview is None:
            return
        current = int(self.h_window.value)
        fails = [e.window_index for e in self._overview.snapshot() if e.outcome != "success"]
        after = [i for i in fails if i > current] or fails
        if after:
            self.h_window.value = after[0]
