"""The panel's controls, generated from the option table (ffinit_core/options.py): which
options have one (``CONTROLS``), each control's kind and range (``option_control``), a typed
number read as a number (``parse``: ``1e3`` is 1000, an integer option's decimals rounded
with a note, anything else a red note that keeps the previous value) and a value held to
its option's range with a message (``clamp``).

Numbers are text fields read here, not the browser's number inputs: those misread typed
numbers before the server sees them (viser 1.1.1, measured in chromium: ``1e3`` in K -> 13,
``1.5`` -> 1, ``1e-3`` in a float field -> -13, ``1e0`` in a slider's field -> 10)."""

from __future__ import annotations

import math
from typing import Any

from app.evidence import fmt
from ffinit_core.errors import ConfigError
from ffinit_core.options import OptionSpec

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
#: Note kinds of ``parse``: the value was changed to fit (rounded, clamped), or refused.
ADJUSTED, INVALID = "adjusted", "invalid"


def model_profiles() -> tuple[str, ...]:
    """Emulator profile names (the model dropdown)."""
    from ffinit_core.models.factory import EMULATOR_PROFILES

    return tuple(EMULATOR_PROFILES)


def option_control(gui: Any, spec: OptionSpec, label: str, value: Any, methods: Any) -> Any:
    """The control of one option from the option table: a checkbox, a dropdown (methods:
    the method dropdown's choices), or for a number a text field (read by ``parse``; its
    hint gives the valid range)."""
    hint = f"{spec.doc} ({spec.expected()})"
    if spec.kind is bool:
        return gui.add_checkbox(label, bool(value), hint=hint)
    if spec.name in ("method", "model") or spec.choices:
        options = {
            "method": methods,
            "model": model_profiles(),
        }.get(spec.name, spec.choices)
        if value not in options:
            options = (value, *options)
        return gui.add_dropdown(label, tuple(options), initial_value=value, hint=hint)
    return gui.add_text(label, shown(spec, value), hint=hint)


def is_number(spec: OptionSpec) -> bool:
    """A numeric option (its control is a text field read by ``parse``)."""
    return spec.kind in (int, float) and not spec.choices


def shown(spec: OptionSpec, value: Any) -> str:
    """A value as its field shows it: an integer plainly (2147483647, not 2.15e+9)."""
    if value is None:
        return ""
    if spec.kind is int:
        return str(int(value))
    return f"{float(value):.6g}"


def parse(spec: OptionSpec, text: Any, last_valid: Any) -> tuple[Any, str, str]:
    """(value, note, kind) of what was typed in a number field: read as a number (``1e3``,
    ``2.5``, `` 40 ``); an integer option's decimals rounded half up, saying so; then held
    to the range (``clamp``). kind: "" (taken as typed), ADJUSTED (the note says how) or
    INVALID (not a finite number: the previous value is kept and the note says so)."""
    raw = str(text).strip()
    try:
        x = float(raw)
    except ValueError:
        x = math.nan
    if not math.isfinite(x):
        what = repr(raw) if raw else "an empty field"
        note = f"{spec.name}: {what} is not a number: kept {shown(spec, last_valid)}"
        return last_valid, note, INVALID
    notes = []
    if spec.kind is int and x != math.floor(x):
        rounded = math.floor(x + 0.5)
        notes.append(f"{spec.name} = {raw} is not an integer: rounded to {rounded}")
        x = rounded
    value, note = clamp(spec, int(x) if spec.kind is int else x, last_valid)
    if note:
        notes.append(note)
    return value, "; ".join(notes), ADJUSTED if notes else ""


def clamp(spec: OptionSpec, value: Any, last_valid: Any) -> tuple[Any, str]:
    """(value held to the option's range, message or ""): a number outside the range goes to
    the nearest end, an integer option is rounded (``OptionSpec.nearest``), anything
    unreadable goes back to the last valid value. The message names the option, the value
    and the range."""
    try:
        return spec.check(value), ""
    except ConfigError:
        pass
    try:
        fixed = spec.nearest(value)
    except ConfigError:
        return last_valid, f"{spec.name} = {value!r} is not {spec.expected()}: kept {last_valid!r}"
    given = shown(spec, value) if float(value).is_integer() or spec.kind is float else fmt(value)
    return fixed, f"{spec.name} = {given} is outside {spec.expected()}: set to {shown(spec, fixed)}"
