"""The calibration registry of the synthetic world and the emulator (world/registry.py).

``REGISTRY.value("imu.gyro_noise", {"rig": "euroc"})``, ``REGISTRY.entry(name, scope)``,
``fitted_parameters()`` (the fitted entries and the evaluation cells each moves),
``parameter_table()`` (one row per entry, for the docs and sweeps).
"""

from __future__ import annotations

from ffinit_core.world import entries_emulator, entries_image, entries_sensor
from ffinit_core.world.registry import (
    ALL_METHODS,
    MODEL_METHODS,
    PROVENANCES,
    SIM_AREAS,
    Entry,
    Fit,
    Moves,
    Registry,
)

REGISTRY = Registry(entries_sensor.ENTRIES + entries_image.ENTRIES + entries_emulator.ENTRIES)


def fitted_parameters(kind: str | None = "paper") -> list[Entry]:
    """The fitted entries: kind "paper" (tuned to cells of the paper's tables: what they move
    takes the reproduction's ‡), "real" (to statistics of real data), None (both). Each has
    ``fit`` (the target: cells, sequence, script) and ``moves`` (``Moves.covers(method, group,
    model, sequence)``: the evaluation cells it moves)."""
    return REGISTRY.fitted(kind)


def moved_by(method: str, group: str, model: str = "*", sequence: str = "*",
             kind: str | None = "paper") -> list[Entry]:  # fmt: skip
    """The fitted entries (of kind) that move the result of method on a sequence of group
    (tumvi / euroc / degraded) with the emulator profile model ("*": any)."""
    return [e for e in fitted_parameters(kind) if e.moves.covers(method, group, model, sequence)]


__all__ = [
    "ALL_METHODS", "MODEL_METHODS", "PROVENANCES", "REGISTRY", "SIM_AREAS", "Entry", "Fit",
    "Moves", "Registry", "fitted_parameters", "moved_by",
]  # fmt: skip
