"""The calibration registry: every world and emulator parameter, its value, unit and provenance.

One ``Entry`` per (parameter name, scope): the value a rig, a scene or an emulator profile
takes (scope ``"*"``: every one that has no entry of its own), its unit, where it comes from
and the plausible real range a sweep may explore. The simulator (sim/rigs.py, sim/spec.py,
sim/scene.py, sim/generate.py), the emulator's profiles (models/profiles.py) and the
reproduction (its ‡ marks) read their numbers here and nowhere else; the entries themselves
are in ``world/entries_*.py`` (plain data).

Provenance, one of:

- ``measured``: computed from a file (which) by a script (which);
- ``sourced``: a datasheet, a dataset's calibration, a public project's config (cited);
- ``fitted``: tuned until a target came out; ``fit`` names the target: cells of the paper's
  tables (``Fit.kind == "paper"``: the reproduction marks what such a parameter moves with ‡)
  or a statistic of real data (``"real"``: e.g. the real EuRoC clip's image statistics);
- ``assumed``: chosen without a measurement or a source (the reason is given): the
  regime map (issue 27) sweeps these first.

Names are ``area.field``: ``rig`` (nominal sensor geometry and rates), ``imu`` (noise, biases),
``image`` (image formation), ``calib`` (the calibration error the estimator does not know),
``texture`` and ``scene`` (the rendered world), ``emulator`` (the emulated model's errors).
A spec overrides the sim-side ones (``image:`` keys, ``world: {name: value}``), an emulator
profile the ``emulator`` ones.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ffinit_core.errors import ConfigError

PROVENANCES = ("measured", "sourced", "fitted", "assumed")
#: The scopes an entry may have, by kind (a name's entries are all of one kind, or "*").
RIGS = ("tumvi", "euroc", "d455")
SCENES = (
    "room", "lowtex", "repetitive", "outdoor", "office", "printer", "lift", "outdoor_far",
    "open_sky",
)  # fmt: skip
PROFILES = ("perfect", "vggt", "pi3")
SCOPE_KINDS = {"rig": RIGS, "scene": SCENES, "profile": PROFILES}
#: Areas the simulator reads (a spec may override them); the emulator's is "emulator".
SIM_AREAS = ("rig", "imu", "image", "calib", "texture", "scene")
#: The evaluation's sequence groups and the rig / scenes of each.
GROUP_RIG = {"tumvi": "tumvi", "euroc": "euroc", "degraded": "d455"}
#: The registered methods that read the model's prediction (and the one that does not).
MODEL_METHODS = ("ff", "sc", "lc", "dep_ab", "dep_const")
ALL_METHODS = ("ff", "sc", "dongsi", "lc", "dep_ab", "dep_const")


@dataclass(frozen=True)
class Fit:
    """What a fitted parameter was tuned to. kind "paper": cells (table label, row, column)
    of the paper's tables, on sequence (ours); "real": a statistic of real data (what, which
    file), by script."""

    kind: str
    target: str
    sequence: str
    script: str
    cells: tuple[tuple[str, str, str], ...] = ()


@dataclass(frozen=True)
class Moves:
    """The evaluation cells a parameter moves: the methods (registered names), the sequence
    groups (tumvi / euroc / degraded), the emulator profiles it acts through ("*": whichever
    the cell uses, or none), and optionally only some sequences of those groups."""

    methods: tuple[str, ...] = ALL_METHODS
    groups: tuple[str, ...] = tuple(GROUP_RIG)
    models: tuple[str, ...] = ("*",)
    sequences: tuple[str, ...] = ("*",)

    def covers(self, method: str, group: str, model: str = "*", sequence: str = "*") -> bool:
        """True when a cell of this method, group, model and sequence moves with it."""
        return (
            method in self.methods
            and group in self.groups
            and ("*" in self.models or model in self.models or model == "*")
            and ("*" in self.sequences or sequence in self.sequences or sequence == "*")
        )


@dataclass(frozen=True)
class Entry:
    """One parameter's value for one scope (module doc). range: the plausible real range of
    the value (of a vector's norm), for sweeps; None where it is a switch or a choice.
    moves: the evaluation cells it moves (None: derived from its area and scope, ``moves``)."""

    name: str
    scope: str
    value: Any
    unit: str
    provenance: str
    source: str
    doc: str
    range: tuple[float, float] | None = None
    fit: Fit | None = None
    moves_: Moves | None = field(default=None, repr=False)

    @property
    def area(self) -> str:
        return self.name.split(".", 1)[0]

    @property
    def field(self) -> str:
        return self.name.split(".", 1)[1]

    @property
    def moves(self) -> Moves:
        if self.moves_ is not None:
            return self.moves_
        return default_moves(self.area, self.scope)


def default_moves(area: str, scope: str) -> Moves:
    """What a parameter of this area and scope moves when its entry says nothing narrower: a
    rig's parameters every method on that rig's group, a scene's the groups using it, an
    emulator profile's the methods reading the model, through that profile."""
    if scope in RIGS:
        return Moves(groups=tuple(g for g, r in GROUP_RIG.items() if r == scope))
    if scope in SCENES:
        groups = ("tumvi", "euroc") if scope == "room" else ("degraded",)
        return Moves(groups=groups if scope in ("room", *_DEGRADED_SCENES) else ())
    if area == "emulator":
        return Moves(methods=MODEL_METHODS, models=(scope,) if scope in PROFILES else ("*",))
    return Moves()


_DEGRADED_SCENES = ("office", "printer", "lift", "outdoor_far", "open_sky")


class Registry:
    """The entries, looked up by name and scope."""

    def __init__(self, entries: Iterable[Entry]):
        self.entries: tuple[Entry, ...] = tuple(entries)
        self._by: dict[tuple[str, str], Entry] = {}
        for e in self.entries:
            if (e.name, e.scope) in self._by:
                raise ValueError(f"registry: {e.name} [{e.scope}] twice")
            if e.provenance not in PROVENANCES:
                raise ValueError(f"registry: {e.name} [{e.scope}]: provenance {e.provenance!r}")
            if (e.provenance == "fitted") != (e.fit is not None):
                raise ValueError(f"registry: {e.name} [{e.scope}]: fitted iff it has a fit")
            self._by[(e.name, e.scope)] = e
        self.kind: dict[str, str] = {}
        for e in self.entries:
            k = next((k for k, s in SCOPE_KINDS.items() if e.scope in s), "*")
            have = self.kind.setdefault(e.name, k)
            if k != "*" and have not in ("*", k):
                raise ValueError(f"registry: {e.name} has scopes of kinds {have} and {k}")
            if have == "*":
                self.kind[e.name] = k

    def names(self, areas: Iterable[str] | None = None) -> list[str]:
        """Every parameter name (of these areas), in registry order."""
        areas = None if areas is None else set(areas)
        out: dict[str, None] = {}
        for e in self.entries:
            if areas is None or e.area in areas:
                out[e.name] = None
        return list(out)

    def has(self, name: str, scope: str) -> bool:
        """True when name has an entry of its own for scope (not the "*" one)."""
        return (name, scope) in self._by

    def entry(self, name: str, scope: str = "*") -> Entry:
        """The entry of name for scope (its own, else the "*" one); ConfigError if none."""
        e = self._by.get((name, scope)) or self._by.get((name, "*"))
        if e is None:
            if name not in self.kind:
                raise ConfigError(name, None, f"a parameter of the registry ({_near(name, self)})")
            raise ConfigError(name, scope, "a scope the registry gives it a value for")
        return e

    def scope_of(self, name: str, context: Mapping[str, str]) -> str:
        """The scope of name in a context {"rig": .., "scene": .., "profile": ..}."""
        kind = self.kind.get(name)
        if kind is None:
            raise ConfigError(name, None, f"a parameter of the registry ({_near(name, self)})")
        return context.get(kind, "*") if kind != "*" else "*"

    def value(self, name: str, context: Mapping[str, str] | None = None) -> Any:
        """The value of name in context (module doc), the registry's default."""
        return self.entry(name, self.scope_of(name, context or {})).value

    def values(self, areas: Iterable[str], context: Mapping[str, str]) -> dict[str, Any]:
        """{name: value} of every parameter of these areas that has a value in context."""
        out = {}
        for name in self.names(areas):
            scope = self.scope_of(name, context)
            if (name, scope) in self._by or (name, "*") in self._by:
                out[name] = self.entry(name, scope).value
        return out

    def check_override(self, name: str, value: Any, context: Mapping[str, str]) -> Any:
        """value as the parameter's type (a number, an integer, a vector of the default's
        length, a switch, a choice); ConfigError naming the parameter otherwise."""
        default = self.value(name, context)
        return coerce(name, value, default)

    def sweepable(self, areas: Iterable[str] | None = None) -> list[Entry]:
        """The entries a sweep can vary (those with a plausible range), of these areas."""
        areas = None if areas is None else set(areas)
        return [e for e in self.entries
                if e.range is not None and (areas is None or e.area in areas)]  # fmt: skip

    def level_value(self, name: str, level: float, context: Mapping[str, str]) -> Any:
        """The value a sweep gives name at ``level`` in context: the level itself (an
        integer parameter's rounded), or for a vector the default's direction at that norm
        (a zero default: equal components). ConfigError naming the parameter when it has no
        plausible range there or the level lies outside it."""
        scope = self.scope_of(name, context)
        e = self.entry(name, scope)
        if e.range is None:
            names = ", ".join(dict.fromkeys(x.name for x in self.sweepable(SIM_AREAS)))
            raise ConfigError(name, level, f"a sweepable world parameter: {names}")
        lo, hi = e.range
        what = "norm " if isinstance(e.value, tuple) else ""
        if isinstance(level, bool) or not isinstance(level, int | float) or not (
            lo <= level <= hi
        ):
            raise ConfigError(name, level, f"a {what}value in its plausible range {lo:g}..{hi:g}"
                              f"{' ' + e.unit if e.unit else ''} ({e.scope} entry of the "
                              "registry)")  # fmt: skip
        if isinstance(e.value, tuple):
            v = np.asarray(e.value, dtype=float)
            n = float(np.linalg.norm(v))
            d = v / n if n > 0 else np.ones_like(v) / np.sqrt(v.size)
            return tuple(float(x) for x in d * float(level))
        if isinstance(e.value, int) and not isinstance(e.value, bool):
            return int(round(level))
        return float(level)

    def fitted(self, kind: str | None = None) -> list[Entry]:
        """The fitted entries (of one Fit.kind: "paper" or "real")."""
        return [
            e for e in self.entries
            if e.fit is not None and (kind is None or e.fit.kind == kind)
        ]  # fmt: skip


def coerce(name: str, value: Any, default: Any) -> Any:
    """value checked against the kind of default (Registry.check_override)."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(name, value, "true or false")
        return value
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(name, value, "a text")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(name, value, "an integer")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(name, value, "a number")
        return float(value)
    if isinstance(default, tuple):
        if not isinstance(value, list | tuple) or len(value) != len(default):
            raise ConfigError(name, value, f"a list of {len(default)} values")
        return tuple(coerce(f"{name}[{i}]", v, d) for i, (v, d) in
                     enumerate(zip(value, default, strict=True)))  # fmt: skip
    raise ConfigError(name, value, f"a value like {default!r}")


def _near(name: str, reg: Registry) -> str:
    area = name.split(".", 1)[0]
    same = [n for n in reg.names() if n.split(".", 1)[0] == area]
    if same:
        return f"one of {', '.join(same)}"
    return f"areas {', '.join(sorted({n.split('.')[0] for n in reg.names()}))}"
