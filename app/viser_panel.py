"""The viser control panel: controls, a 3D scene of the current attempt, status, overview.

Callbacks never compute: every change builds a ``Request`` from the handles and posts it to
the one ``LatestWorker``; the worker runs the newest request, logs it to Rerun through the
sink and then redraws the scene and the status here (``apply``): the scene is the
``AttemptScene`` the sink built while logging the attempt (app/scene.py, drawn by
app/viser_scene.py). The panel keeps that attempt only, and a bounded list of summaries
(app/history.py). The sequence overview runs in the same worker between requests. The
Rerun web viewer is embedded in a docked panel.
"""

from __future__ import annotations

import html
import threading
import time
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import viser

from app.history import PanelHistory
from app.overview import OUTCOME_COLORS, OverviewJob, counts, outcome_of, strip_html
from app.scene import METHOD_COLORS, AttemptScene, attempt_scene, compare_gravity
from app.viser_scene import SCENE_STRIDE, draw_attempt
from app.worker import AttemptOutcome, LatestWorker, Request, run_request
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
}
#: Handle attributes that keep their earlier names (h_window is the window-index slider).
HANDLE_NAMES = {"window": "window_s", "grid": "grid_n"}
#: Options shown as sliders (small ranges); other numbers are fields bounded by the range.
SLIDERS = ("window", "keyframes", "grid")
NO_JUMP = "—"
MAX_JUMP_OPTIONS = 300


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


def _fmt(value: Any, unit: str = "", digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "–"
    return f"{value:.{digits}g}{unit}"


def status_html(outcome: AttemptOutcome | None, pending: bool = False) -> str:
    """Success / failure category and reason in large letters, errors and timings."""
    if outcome is None:
        return '<div id="ffinit-status" data-attempt="-1">waiting for the first attempt…</div>'
    res = outcome.result
    head = f"attempt {outcome.attempt} · window {outcome.window_index}"
    if res is not None:
        head += f" · t = {res.t_new_s:.2f} s · {res.method} · {res.model}"
    if res is None:
        kind, color, title, reason, message = "error", "#000", "ERROR", "bad request", outcome.error
    elif res.success:
        kind, color, title, reason, message = (
            "success",
            OUTCOME_COLORS["success"],
            "SUCCESS",
            "",
            "",
        )
    else:
        f = res.failure
        kind = outcome_of(res)
        color, title, reason, message = (
            OUTCOME_COLORS.get(kind, "#000"),
            f"FAILED · {f.category}",
            f.reason,
            f.message,
        )
        if f.measured is not None and f.threshold is not None:
            message += f" (measured {f.measured:.4g} vs threshold {f.threshold:.4g})"
    rows = ""
    if res is not None:
        e = res.errors or {}
        for key, unit, label in (
            ("gravity_deg", "°", "gravity"),
            ("velocity_mps", " m/s", "velocity"),
            ("scale_pct", " %", "scale"),
        ):
            rows += (
                f"<tr><td>{label}</td><td>{_fmt(e.get(key + '_linear'), unit)}</td>"
                f"<td>{_fmt(e.get(key + '_refined'), unit)}</td></tr>"
            )
    timing = ""
    if res is not None and res.timing_ms:
        timing = " · ".join(f"{k} {_fmt(v, ' ms', 3)}" for k, v in res.timing_ms.items())
    compare = ""
    if outcome.compare:
        compare = (
            "<table style='width:100%'><tr><th>method</th><th>outcome</th>"
            "<th>gravity</th><th>ms</th></tr>"
        )
        for method, r in outcome.compare.items():
            g = (r.errors or {}).get("gravity_deg_refined") or (r.errors or {}).get(
                "gravity_deg_linear"
            )
            out = "success" if r.success else (r.failure.reason if r.failure else "?")
            compare += (
                f"<tr><td style='color:rgb{METHOD_COLORS.get(method, (0, 0, 0))}'>{method}</td>"
                f"<td>{html.escape(out)}</td><td>{_fmt(g, '°')}</td>"
                f"<td>{_fmt((r.timing_ms or {}).get('total'), '', 3)}</td></tr>"
            )
        compare += "</table>"
    busy = " <span style='color:#888'>(running…)</span>" if pending else ""
    return (
        f'<div id="ffinit-status" data-attempt="{outcome.attempt}" data-outcome="{kind}">'
        f'<div style="font-size:2.1em;font-weight:800;color:{color};line-height:1.1">{title}</div>'
        f'<div style="font-size:1.25em;font-weight:600;color:{color}">{html.escape(reason)}</div>'
        f'<div style="font-size:0.95em">{html.escape(message or "")}</div>'
        f'<div style="font-size:0.8em;color:#555">{html.escape(head)}{busy}</div>'
        "<table style='width:100%;font-size:0.85em'>"
        "<tr><th></th><th>linear</th><th>refined</th></tr>"
        f"{rows}</table>"
        f'<div style="font-size:0.75em;color:#555">{html.escape(timing)}</div>{compare}</div>'
    )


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
        self.worker = LatestWorker(
            self._handle,
            on_dropped=self._dropped,
            on_error=self._error,
            idle_step=self._overview_step,
        )
        config = session.config(dict(start or {}))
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
        self.h_status = gui.add_html(status_html(None))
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
        for name, handle in self._controls.items():  # h_K, h_window_s, h_grid_n, h_seed, ...
            setattr(self, f"h_{HANDLE_NAMES.get(name, name)}", handle)
        with gui.add_folder("Run"):
            self.h_run = gui.add_button("Run", color="blue")
            self.h_auto = gui.add_checkbox("auto-run", auto_run)
            self.h_compare = gui.add_checkbox("compare all methods", False)
            self.h_overview_on = gui.add_checkbox("sequence overview", overview)
            self.h_save = gui.add_button("Save recording")
            self.h_saved = gui.add_markdown("")
        for handle in self._controls.values():
            handle.on_update(lambda _e: self._changed(config_changed=True))
        self.h_model.on_update(lambda _e: self._update_provenance())
        self.h_window.on_update(lambda _e: self._changed(config_changed=False))
        self.h_compare.on_update(lambda _e: self._changed(config_changed=False))
        self.h_run.on_click(lambda _e: self.request_run())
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
        """The control of one option: its kind and bounds from the option table."""
        gui = self.server.gui
        if spec.kind is bool:
            return gui.add_checkbox(label, bool(value), hint=spec.doc)
        if spec.name in ("method", "model") or spec.choices:
            options = {
                "method": self.session.methods(),
                "model": model_profiles(),
            }.get(spec.name, spec.choices)
            if value not in options:
                options = (value, *options)
            return gui.add_dropdown(label, tuple(options), initial_value=value, hint=spec.doc)
        step = spec.step or (1 if spec.kind is int else None)
        if spec.name in SLIDERS and spec.lo is not None and spec.hi is not None:
            return gui.add_slider(label, spec.lo, spec.hi, step, value, hint=spec.doc)
        return gui.add_number(label, value, min=spec.lo, max=spec.hi, step=step, hint=spec.doc)

    def _provenance(self, model: str) -> str:
        seq = self.session.sequence
        cached = self.session.cache_dir is not None
        return provenance_note(getattr(seq, "synthetic", True), model, cached)

    def _update_provenance(self) -> None:
        """The note follows the model dropdown (emulated vs replayed from the cache)."""
        self.h_provenance.content = self._provenance(str(self.h_model.value))

    def params(self) -> dict[str, Any]:
        """The option values the controls hold now, cast to each option's type (the range
        is checked where the attempt is configured, so a bad value is shown, not raised)."""
        values = {}
        for name, handle in self._controls.items():
            kind, value = OPTIONS[name].kind, handle.value
            values[name] = kind(value) if kind in (int, float, bool) else value
        return values

    # ------------------------------------------------------------------ requests (light)
    def _changed(self, config_changed: bool) -> None:
        if config_changed:
            self._resize_window_slider()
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
            self.worker.submit(request)
        return rid

    def _resize_window_slider(self) -> None:
        try:
            n = len(self.session.attempt_times(self.session.config(self.params()).window.window_s))
        except Exception:  # noqa: BLE001 - a bad value shows up when the attempt runs
            return
        if n >= 1 and self.h_window.max != n - 1:
            self.h_window.max = n - 1
            if self.h_window.value > n - 1:
                self.h_window.value = n - 1

    # ------------------------------------------------------------------ worker side
    def _handle(self, request: Request) -> None:
        attempt, self._attempts = self._attempts, self._attempts + 1
        outcome = run_request(
            self.session, request.window_index, request.params, compare=request.compare,
            sink=self.sink, attempt=attempt,
        )  # fmt: skip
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
        self.h_status.content = status_html(outcome)

    def apply(self, outcome: AttemptOutcome) -> AttemptScene | None:
        """Redraw the scene and the status for a finished attempt; returns the scene drawn."""
        scene = self.scene_of(outcome)
        self.h_status.content = status_html(outcome)
        self.draw_scene(scene)
        if self._overview is not None:
            self._draw_overview()
        return scene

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
            self._overview.cancelled = True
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
        """The 'jump to failure' list: its entries are '<window>: <reason>'."""
        choice = self.h_failures.value
        if choice != NO_JUMP:
            self.h_window.value = int(choice.split(":", 1)[0])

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
        while not self._closed:
            time.sleep(0.25)
            if self.h_play.value and self.worker.idle():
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
            note = f"saved `{out}` ({len(self.book)} units"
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
            self._overview.cancelled = True
        self.worker.stop()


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
