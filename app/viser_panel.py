"""The viser control panel: controls, a 3D scene of the current attempt, status, overview.

Callbacks never compute: every change builds a ``Request`` from the handles and posts it to
the one ``LatestWorker``; the worker runs the newest request, logs it to Rerun through the
sink and then redraws the scene and the status here (``apply``): the scene is the
``AttemptScene`` the sink built while logging the attempt (app/scene.py, drawn by
app/viser_scene.py). The panel keeps that attempt only, and a bounded list of summaries
(app/history.py). The sequence overview runs in the same worker between requests. The
Rerun web viewer is embedded in a docked panel.

The panel cannot freeze: every control is held to its option's range (a value outside is
clamped, with a message), the status says which attempt runs in which stage and how many
requests wait, Cancel stops a running attempt at its next checkpoint (a ``cancelled``
outcome), a newer request replaces an attempt that has run longer than ``SUPERSEDE_S``, and
a user's request interrupts a running overview step. The status block is pinned at the top.
"""

from __future__ import annotations

import html
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import viser

from app.check_table import checks_html
from app.evidence import CATEGORIES, evidence_plots, fmt, fmt_ms, legend_html, svg
from app.history import PanelHistory
from app.overview import OUTCOME_COLORS, OverviewJob, counts, outcome_of, strip_html
from app.scene import METHOD_COLORS, AttemptScene, attempt_scene, compare_gravity, region_scales
from app.viser_scene import SCENE_STRIDE, draw_attempt
from app.worker import AttemptOutcome, LatestWorker, Request, run_request
from ffinit_core.errors import ConfigError
from ffinit_core.methods.base import CancelToken
from ffinit_core.options import OPTIONS, OptionSpec
from ffinit_core.session import InitializerSession

SYNTHETIC_NOTE = (
    "**Synthetic data, emulated model.** The sequences are rendered by the simulator and the "
    "point maps come from an emulator of a feed-forward model (no real network runs here)."
)
#: The options the panel has a control for, in order, with their labels; each control's
#: kind, range, step and cast come from the option table (ffinit_core/options.py).
CONTROLS: dict[str, str] = {
    "K": "K (points / frame)",
    "window": "window length [s]",
    "keyframes": "keyframes",
    "grid": "grid n",
    "ransac": "RANSAC",
    "ransac_iterations": "iterations",
    "ransac_threshold": "threshold",
    "conf_threshold": "confidence threshold",
    "method": "method",
    "model": "model profile",
    "seed": "seed",
    # acceptance thresholds: how close a check came, and what would pass
    "min_rotation": "min rotation [deg]",
    "ransac_min_inliers": "min RANSAC inliers",
    "max_reproj_residual": "max residual [px]",
}
#: Handle attributes that keep their earlier names (h_window is the window-index slider).
HANDLE_NAMES = {"window": "window_s", "grid": "grid_n"}
#: Options shown as sliders (small ranges); other numbers are fields bounded by the range.
SLIDERS = ("window", "keyframes", "grid")
NO_JUMP = "—"
MAX_JUMP_OPTIONS = 300
#: A newer request replaces (cancels) a running attempt older than this (seconds).
SUPERSEDE_S = 1.0
#: How often the running indicator is refreshed (seconds).
TICK_S = 0.25
#: Keeps the status folder (``#ffinit-status`` and the Cancel button) at the top of the
#: scrolling panel: the folder is made sticky, its ancestors inside the scroll area lose
#: their ``overflow: hidden`` (which would stop a sticky child from sticking).
PIN_CSS = (
    "<style>"
    ".mantine-ScrollArea-viewport div:has(.mantine-Paper-root #ffinit-status)"
    "{overflow:visible !important}"
    ".mantine-ScrollArea-viewport .mantine-Paper-root:has(#ffinit-status)"
    "{position:sticky;top:0;z-index:20;background:#fff;box-shadow:0 2px 4px #0002}"
    "</style>"
)


def model_profiles() -> tuple[str, ...]:
    """Emulator profile names (the model dropdown)."""
    from ffinit_core.models.factory import EMULATOR_PROFILES

    return tuple(EMULATOR_PROFILES)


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


# ---------------------------------------------------------------------- what the panel shows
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
    message = f.message
    if f.measured is not None and f.threshold is not None:
        margin = f.measured - f.threshold
        message += (
            f" (measured {fmt(f.measured)}, threshold {fmt(f.threshold)}, "
            f"margin {'+' if margin > 0 else ''}{fmt(margin)})"
        )
    return kind, OUTCOME_COLORS.get(kind, "#000"), title, f.reason, message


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
            f'{PIN_CSS}<div id="ffinit-status" data-attempt="-1" {attrs}>'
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
                f"<tr><td>{label}</td><td>{fmt(e.get(key + '_linear'), unit)}</td>"
                f"<td>{fmt(e.get(key + '_refined'), unit)}</td></tr>"
            )
    timing = ""
    if res is not None and res.timing_ms:
        timing = " · ".join(f"{k} {fmt_ms(v)}" for k, v in res.timing_ms.items())
    return (
        f'{PIN_CSS}<div id="ffinit-status" data-attempt="{outcome.attempt}" '
        f'data-window="{outcome.window_index}" data-outcome="{kind}" '
        f'data-reason="{html.escape(reason)}" {attrs}>'
        f'<div style="font-size:2.1em;font-weight:800;color:{color};line-height:1.1">{title}</div>'
        f'<div style="font-size:1.25em;font-weight:600;color:{color}">{html.escape(reason)}</div>'
        f'<div style="font-size:0.95em">{html.escape(message or "")}</div>'
        f'<div style="font-size:0.8em;color:#555">{html.escape(head)}</div>{busy}'
        "<table style='width:100%;font-size:0.85em'>"
        "<tr><th></th><th>linear</th><th>refined</th></tr>"
        f"{rows}</table>"
        f'<div style="font-size:0.75em;color:#555">{html.escape(timing)}</div></div>'
    )


def compare_html(compare: dict[str, Any] | None) -> str:
    """Every method on the window: outcome, gravity, velocity, scale, total time, and the
    check that failed (with its margin)."""
    if not compare:
        return ""
    out = [
        "<table id='ffinit-compare' style='width:100%;font-size:0.75em'><tr><th>method</th>"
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
    out.append("</table>")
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
    by_cat: dict[str, list[str]] = {c: [] for c in CATEGORIES}
    for plot in evidence_plots(result):
        by_cat[plot.category].append(svg(plot, f"attempt {attempt} · "))
    parts = []
    for cat in CATEGORIES:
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


@dataclass
class Running:
    """The attempt the worker runs now: its number, request, token and start."""

    attempt: int
    request: Request
    token: CancelToken
    started: float


class VizPanel:
    """The controls, scene and status of one ``ffinit-viz`` session."""

    def __init__(
        self,
        server: viser.ViserServer,
        session: InitializerSession,
        *,
        sink: Any = None,
        book: Any = None,
        start: dict[str, Any] | None = None,
        window_index: int = 0,
        rerun_viewer_url: str | None = None,
        save_path: Path | None = None,
        force: bool = False,
        auto_run: bool = True,
        overview: bool = True,
        on_applied: Callable[[AttemptOutcome], None] | None = None,
    ):
        self.server = server
        self.session = session
        self._attempts = 0  # attempt numbers of this session's requests
        self.grid = _model_grid(session.sequence)
        self.sink = sink
        self.book = book
        self.save_path = save_path
        self.force = force
        self.on_applied = on_applied
        self.history = PanelHistory()  # the current attempt + bounded summaries
        self._request_id = 0
        self._lock = threading.Lock()
        self._closed = False
        self._nodes: dict[str, Any] = {}
        self._overview: OverviewJob | None = None
        self._overview_drawn = 0.0
        self._saved: set[Path] = set()  # files this session wrote (updated in place)
        self._running: Running | None = None
        self._shown: AttemptOutcome | None = None  # the outcome the status shows
        self._status_key: tuple = ()
        self._valid: dict[str, Any] = {}  # the last value of every control within its range
        self._fixing: set[str] = set()  # controls being set back into range
        self.worker = LatestWorker(
            self._handle,
            on_dropped=self._dropped,
            on_error=self._error,
            idle_step=self._overview_step,
            on_submit=self._on_submit,
        )
        config = session.config(dict(start or {}))
        self._window_s = config.window.window_s  # the window length of the slider's range
        self._build_gui(config, window_index, auto_run, overview, rerun_viewer_url)
        server.scene.set_up_direction("+z")
        self._play_thread = threading.Thread(target=self._play_loop, daemon=True)
        self._play_thread.start()
        if overview:
            self.restart_overview()

    # ------------------------------------------------------------------ GUI
    def _build_gui(self, cfg, window_index: int, auto_run: bool, overview: bool, rerun_url) -> None:
        gui = self.server.gui
        seq = self.session.sequence
        gui.configure_theme(control_width="large", show_share_button=False)
        gui.add_markdown(f"### ffinit-viz · {html.escape(getattr(seq, 'name', '?'))}")
        self.h_provenance = gui.add_markdown(self._provenance(cfg.model))
        n = max(len(self.session.attempt_times(cfg.window.window_s)), 1)
        with gui.add_folder("Status"):  # pinned at the top (PIN_CSS)
            self.h_status = gui.add_html(status_html(None))
            self.h_cancel = gui.add_button("Cancel", color="red", hint="stop the running attempt")
        with gui.add_folder("Checks"):
            self.h_checks = gui.add_html("")
            self.h_compare_table = gui.add_html("")
            gui.add_html(legend_html())
        with gui.add_folder("Evidence"):
            self.h_evidence = gui.add_html("")
        with gui.add_folder("Sequence overview"):
            self.h_overview = gui.add_html(strip_html([], n))
        with gui.add_folder("Window"):
            self.h_window = gui.add_slider(
                "window", 0, n - 1, 1, int(np.clip(window_index, 0, n - 1))
            )
            self.h_play = gui.add_checkbox("play", False)
            self.h_next_fail = gui.add_button("next failure →")
            self.h_failures = gui.add_dropdown("jump to failure", (NO_JUMP,), initial_value=NO_JUMP)
        with gui.add_folder("Initializer"):
            self._controls = {
                name: self._option_control(OPTIONS[name], label, cfg.get(name))
                for name, label in CONTROLS.items()
            }
            self.h_input_note = gui.add_markdown("")
        for name, handle in self._controls.items():  # h_K, h_window_s, h_grid_n, h_seed, ...
            setattr(self, f"h_{HANDLE_NAMES.get(name, name)}", handle)
            self._valid[name] = handle.value
        with gui.add_folder("Run"):
            self.h_run = gui.add_button("Run", color="blue")
            self.h_auto = gui.add_checkbox("auto-run", auto_run)
            self.h_compare = gui.add_checkbox("compare all methods", False)
            self.h_overview_on = gui.add_checkbox("sequence overview", overview)
            self.h_save = gui.add_button("Save recording")
            self.h_saved = gui.add_markdown("")
        for name, handle in self._controls.items():
            handle.on_update(lambda _e, name=name: self._control_changed(name))
        self.h_model.on_update(lambda _e: self._update_provenance())
        self.h_window.on_update(lambda _e: self._changed(config_changed=False))
        self.h_compare.on_update(lambda _e: self._changed(config_changed=False))
        self.h_run.on_click(lambda _e: self.request_run())
        self.h_cancel.on_click(lambda _e: self.cancel())
        self.h_save.on_click(lambda _e: threading.Thread(target=self.save, daemon=True).start())
        self.h_next_fail.on_click(lambda _e: self.jump_to_next_failure())
        self.h_failures.on_update(lambda _e: self._jump_to_selected())
        self.h_overview_on.on_update(lambda _e: self.restart_overview())
        if rerun_url:
            panel = gui.add_panel()
            with panel.add_tab("Rerun viewer"):
                gui.add_html(
                    f'<iframe id="ffinit-rerun" title="Rerun viewer" '
                    f'src="{html.escape(rerun_url)}" '
                    'style="width:100%;height:86vh;border:0" allow="fullscreen"></iframe>'
                )
            panel.dock_right()
            panel.set_width(720)

    def _option_control(self, spec: OptionSpec, label: str, value: Any) -> Any:
        """The control of one option: its kind and bounds from the option table (a slider
        and a number field of the same option share the same range and step)."""
        gui = self.server.gui
        hint = f"{spec.doc} ({spec.expected()})"
        if spec.kind is bool:
            return gui.add_checkbox(label, bool(value), hint=hint)
        if spec.name in ("method", "model") or spec.choices:
            options = {
                "method": self.session.methods(),
                "model": model_profiles(),
            }.get(spec.name, spec.choices)
            if value not in options:
                options = (value, *options)
            return gui.add_dropdown(label, tuple(options), initial_value=value, hint=hint)
        step = spec.step or (1 if spec.kind is int else None)
        lo, hi = _bounds(spec)
        if spec.name in SLIDERS and lo is not None and hi is not None:
            return gui.add_slider(label, lo, hi, step, value, hint=hint)
        return gui.add_number(label, value, min=lo, max=hi, step=step, hint=hint)

    def _provenance(self, model: str) -> str:
        seq = self.session.sequence
        cached = self.session.cache_dir is not None
        return provenance_note(getattr(seq, "synthetic", True), model, cached)

    def _update_provenance(self) -> None:
        """The note follows the model dropdown (emulated vs replayed from the cache)."""
        self.h_provenance.content = self._provenance(str(self.h_model.value))

    def params(self) -> dict[str, Any]:
        """The option values the controls hold now, cast to each option's type (every
        control is held to its range by ``_control_changed``)."""
        values = {}
        for name, handle in self._controls.items():
            kind, value = OPTIONS[name].kind, handle.value
            values[name] = kind(value) if kind in (int, float, bool) else value
        return values

    # ------------------------------------------------------------------ requests (light)
    def _control_changed(self, name: str) -> None:
        """A control changed: hold it to its option's range (clamp with a message, or go
        back to the last valid value), then run."""
        if name in self._fixing:
            return
        handle = self._controls[name]
        spec = OPTIONS[name]
        value, note = clamp(spec, handle.value, self._valid.get(name))
        if note:
            self.h_input_note.content = f"**{html.escape(note)}**"
            if value != handle.value:
                self._fixing.add(name)
                try:
                    handle.value = value
                finally:
                    self._fixing.discard(name)
        else:
            self.h_input_note.content = ""
        self._valid[name] = value
        self._changed(config_changed=True, window_changed=name == "window")

    def _changed(self, config_changed: bool, window_changed: bool = False) -> None:
        if config_changed:
            self._resize_window_slider(keep_time=window_changed)
            self.restart_overview()
        if self.h_auto.value:
            self.request_run()

    def request_run(self) -> int:
        """Post the current handles as a request (what Run and auto-run do); returns its id."""
        with self._lock:  # read and submit together: the last submitter holds the newest values
            self._request_id += 1
            rid = self._request_id
            request = Request(
                rid, int(self.h_window.value), self.params(), bool(self.h_compare.value)
            )
            running = self._running
            if running is not None and time.perf_counter() - running.started > SUPERSEDE_S:
                running.token.cancel("replaced by a newer request")
            self.worker.submit(request)
        return rid

    def cancel(self) -> bool:
        """Stop the running attempt (and forget the waiting request); True if one ran."""
        self.worker.drop_pending()
        running = self._running
        if running is None:
            return False
        running.token.cancel("cancelled by the user")
        return True

    def _on_submit(self, _request: Request) -> None:
        """A request goes before the overview: interrupt its running step."""
        job = self._overview
        if job is not None:
            job.interrupt()

    def _resize_window_slider(self, keep_time: bool = False) -> None:
        """The slider's range for the window length; with keep_time the window that ends
        nearest the time under inspection (not the same index) is selected."""
        try:
            window_s = self.session.config(self.params()).window.window_s
            ends = self.session.attempt_times(window_s)
        except Exception:  # noqa: BLE001 - a bad value shows up when the attempt runs
            return
        if len(ends) == 0:
            return
        old = self.session.attempt_times(self._window_s)
        index = int(self.h_window.value)
        t_keep = int(old[min(index, len(old) - 1)]) if len(old) and keep_time else None
        self._window_s = window_s
        n = len(ends)
        if self.h_window.max != n - 1:
            self.h_window.max = n - 1
        if t_keep is not None:
            new = int(np.argmin(np.abs(ends.astype(np.int64) - t_keep)))
            if new != int(self.h_window.value):
                self.h_window.value = new
        elif self.h_window.value > n - 1:
            self.h_window.value = n - 1

    # ------------------------------------------------------------------ worker side
    def _handle(self, request: Request) -> None:
        attempt, self._attempts = self._attempts, self._attempts + 1
        token = CancelToken()
        self._running = Running(attempt, request, token, time.perf_counter())
        self._refresh_status()
        try:
            outcome = run_request(
                self.session, request.window_index, request.params, compare=request.compare,
                sink=self.sink, attempt=attempt, cancel=token,
            )  # fmt: skip
        finally:
            self._running = None
        if self.sink is not None:
            self.sink.log_request(request.request_id, request.params, "ran")
        scene = self.apply(outcome)
        self.history.add(outcome, scene, (time.perf_counter() - request.submitted) * 1e3)
        if self.on_applied is not None:
            self.on_applied(outcome)

    def _dropped(self, request: Request) -> None:
        if self.sink is not None:
            self.sink.log_request(request.request_id, request.params, "dropped")

    def _error(self, request: Request, exc: BaseException) -> None:
        outcome = AttemptOutcome(
            -1, request.window_index, 0, request.params, None, f"{type(exc).__name__}: {exc}"
        )
        if self.sink is not None:
            self.sink.log_exception(exc)
        self._shown = outcome
        self._refresh_status(force=True)

    def apply(self, outcome: AttemptOutcome) -> AttemptScene | None:
        """Redraw the scene, the status, the checks and the evidence for a finished attempt;
        returns the scene drawn."""
        scene = self.scene_of(outcome)
        self._shown = outcome
        self._refresh_status(force=True)
        res = outcome.result
        self.h_checks.content = checks_html(res.checks) if res is not None else ""
        self.h_compare_table.content = compare_html(outcome.compare)
        self.h_evidence.content = evidence_html(res, outcome.attempt)
        self.draw_scene(scene)
        if self._overview is not None:
            self._draw_overview()
        return scene

    def running_text(self) -> str:
        """``running attempt k · stage refine · 2 s`` or "" when nothing runs."""
        running = self._running
        if running is None:
            return ""
        stage = running.token.stage or "start"
        elapsed = time.perf_counter() - running.started
        return f"running attempt {running.attempt} · stage {stage} · {elapsed:.0f} s"

    def _refresh_status(self, force: bool = False) -> None:
        """Re-render the status when what it says changed (the running line included)."""
        running, queued = self.running_text(), self.worker.queued()
        key = (id(self._shown), running, queued)
        if force or key != self._status_key:
            self._status_key = key
            self.h_status.content = status_html(self._shown, running, queued)

    # ------------------------------------------------------------------ scene
    def scene_of(self, outcome: AttemptOutcome) -> AttemptScene | None:
        """The attempt's scene: the one the sink built when it logged the attempt (one
        computation for both views), else built here from the outcome's stage records."""
        if outcome.result is None:
            return None
        if self.sink is not None:
            scene = self.sink.scene_for(outcome.attempt)
            if scene is not None:
                return scene
        calib = getattr(self.session.sequence, "calib", None)
        if calib is None:
            return None
        scene = attempt_scene(
            outcome.result, outcome.records, calib.R_I_C, calib.p_I_C, stride=SCENE_STRIDE
        )
        if outcome.compare:
            scene.compare = compare_gravity(outcome.compare)
        return scene

    def draw_scene(self, geo: AttemptScene | None) -> None:
        """Replace the viser scene's nodes by the attempt's (none when ``geo`` is None)."""
        drawn = {} if geo is None else draw_attempt(self.server.scene, geo, self.grid)
        for name in [n for n in self._nodes if n not in drawn]:
            self._nodes.pop(name).remove()
        self._nodes.update(drawn)

    # ------------------------------------------------------------------ overview
    def restart_overview(self) -> None:
        """Start the overview of the current configuration (cancels the previous one)."""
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
            self._overview = OverviewJob(self.session, self.params(), self.sink)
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
        job = self._overview
        if job is None or (not force and time.monotonic() - self._overview_drawn < 0.5):
            return
        self._overview_drawn = time.monotonic()
        entries = job.snapshot()
        self.h_overview.content = strip_html(entries, job.total, int(self.h_window.value))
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

    # ------------------------------------------------------------------ play, save, close
    def _play_loop(self) -> None:
        """Play steps the window; every tick the running indicator is refreshed."""
        last_step = time.monotonic()
        while not self._closed:
            time.sleep(TICK_S)
            try:
                self._refresh_status()
            except Exception:  # noqa: BLE001 - a closed server; the loop ends with the panel
                pass
            if self.h_play.value and self.worker.idle() and time.monotonic() - last_step >= 0.25:
                last_step = time.monotonic()
                n = int(self.h_window.max) + 1
                self.h_window.value = (int(self.h_window.value) + 1) % max(n, 1)

    def save(self, path: Path | None = None) -> Path | None:
        """Write the session's .rrd (temporary file renamed once its stream is closed)."""
        if self.book is None:
            return None
        from layouts.blueprints import overview as overview_layout

        target = Path(path or self.save_path or default_save_path(self.session.sequence))
        # A file this session saved itself is updated in place (so --record holds the whole
        # session after Ctrl-C even when "Save recording" was pressed before); any other
        # existing file is never overwritten without --force.
        own = target.resolve() in self._saved
        if target.exists() and not (self.force or own) and path is None:
            target = unused_path(target)
        try:
            out = self.book.save(target, force=self.force or own, blueprint=overview_layout())
            self._saved.add(out.resolve())
            note = f"saved `{out.resolve()}` ({len(self.book)} units"
            dropped = getattr(self.book, "dropped", 0)
            if dropped:
                note += f"; the oldest {dropped} left out: the session's book is bounded"
            self.h_saved.content = note + ")"
            return out
        except Exception as exc:  # noqa: BLE001 - shown, the app keeps running
            self.h_saved.content = f"**not saved:** {html.escape(str(exc))}"
            return None

    def wait_idle(self, timeout: float = 30.0) -> bool:
        return self.worker.wait_idle(timeout)

    def close(self) -> None:
        self._closed = True
        if self._overview is not None:
            self._overview.cancel()
        if self._running is not None:
            self._running.token.cancel("the panel closed")
        self.worker.stop()


def _bounds(spec: OptionSpec) -> tuple[float | None, float | None]:
    """The control's range: the option's, with an open lower bound moved in by one step."""
    lo, hi = spec.lo, spec.hi
    if lo is not None and spec.lo_open:
        lo = lo + (spec.step or (1 if spec.kind is int else 1e-6))
    return lo, hi


def clamp(spec: OptionSpec, value: Any, last_valid: Any) -> tuple[Any, str]:
    """(value held to the option's range, message or ""): a number outside the range goes to
    the nearest end, an integer option is rounded, anything unreadable goes back to the last
    valid value. The message names the option, the value and the range."""
    try:
        return spec.check(value), ""
    except ConfigError:
        pass
    if spec.kind in (int, float):
        try:
            v = float(value)
        except (TypeError, ValueError):
            v = float("nan")
        if np.isfinite(v):
            lo, hi = _bounds(spec)
            fixed = v
            if lo is not None:
                fixed = max(fixed, lo)
            if hi is not None:
                fixed = min(fixed, hi)
            fixed = int(round(fixed)) if spec.kind is int else fixed
            try:
                fixed = spec.check(fixed)
                return (
                    fixed,
                    f"{spec.name} = {fmt(v)} is outside {spec.expected()}: set to {fmt(fixed)}",
                )
            except ConfigError:
                pass
    return last_valid, f"{spec.name} = {value!r} is not {spec.expected()}: kept {last_valid!r}"


def _model_grid(sequence: Any) -> Any:
    """The model-grid camera (frusta in the scene), or None for a sequence without one."""
    try:
        from ffinit_core.camera import model_grid_for

        return model_grid_for(sequence)
    except Exception:  # noqa: BLE001 - frusta are drawn with a default field of view
        return None


def default_save_path(sequence: Any) -> Path:
    stamp = datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S")
    return Path("recordings") / f"ffinit-{getattr(sequence, 'name', 'seq')}-{stamp}.rrd"


def unused_path(path: Path) -> Path:
    """path, or path-1, path-2, ... : the first that does not exist (never overwrite)."""
    k = 1
    candidate = path
    while candidate.exists():
        candidate = path.with_name(f"{path.stem}-{k}{path.suffix}")
        k += 1
    return candidate
