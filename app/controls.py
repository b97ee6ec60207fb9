"""The panel's controls, generated from the option table (ffinit_core/options.py): which
options have one (``CONTROLS``), each control's kind, range and step (``option_control``),
and a value held to its option's range with a message (``clamp``)."""

from __future__ import annotations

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
#: Options shown as sliders (small ranges); other numbers are fields bounded by the range.
SLIDERS = ("window", "keyframes", "grid")


def model_profiles() -> tuple[str, ...]:
    """Emulator profile names (the model dropdown)."""
    from ffinit_core.models.factory import EMULATOR_PROFILES

    return tuple(EMULATOR_PROFILES)


def option_control(gui: Any, spec: OptionSpec, label: str, value: Any, methods: Any) -> Any:
    """The control of one option: its kind and bounds from the option table (a slider
    and a number field of the same option share the same range and step); methods: the
    method dropdown's choices."""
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
    step = spec.step or (1 if spec.kind is int else None)
    lo, hi = spec.bounds()
    if spec.name in SLIDERS and lo is not None and hi is not None:
        return gui.add_slider(label, lo, hi, step, value, hint=hint)
    return gui.add_number(label, value, min=lo, max=hi, step=step, hint=hint)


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
    return (
        fixed,
        f"{spec.name} = {fmt(float(value))} is outside {spec.expected()}: set to {fmt(fixed)}",
    )
