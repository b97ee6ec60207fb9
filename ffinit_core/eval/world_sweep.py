"""World sweeps (``ffinit-eval --world NAME=v1,v2``): a registry parameter of the simulated
world at several levels, each simulated sequence re-rendered per level (sim/variants.py,
cached by its render hash) and evaluated like any other.

A level is the parameter's value, or a vector parameter's norm along its default's
direction (``Registry.level_value``); it must lie in the registry's plausible range of the
parameter for the sequence's rig and scene.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ffinit_core.errors import ConfigError
from ffinit_core.world import REGISTRY, SIM_AREAS


def sweepable_world() -> list[str]:
    """The world parameters a sweep can vary (those with a plausible range)."""
    return list(dict.fromkeys(e.name for e in REGISTRY.sweepable(SIM_AREAS)))


def parse_world(text: str) -> tuple[str, list[float]]:
    """``NAME=v1,v2,...`` -> (registry parameter, levels); ConfigError when malformed or
    NAME is not a sweepable world parameter."""
    name, sep, rest = text.partition("=")
    name = name.strip()
    if not sep or not rest.strip() or not name:
        raise ConfigError("world", text, "NAME=v1,v2,... e.g. texture.contrast=10,45")
    names = sweepable_world()
    if name not in names:
        raise ConfigError("world", text, f"a sweepable world parameter: {', '.join(names)}")
    try:
        values = [float(item) for item in rest.split(",")]
    except ValueError:
        raise ConfigError(f"world {name}", rest, "a comma list of numbers") from None
    if len(set(values)) != len(values):
        raise ConfigError("world", text, "distinct values")
    return name, values


@dataclass(frozen=True)
class WorldPlan:
    """One world sweep: per sequence label its sample folder and spec, the levels, and
    where the variants and the outputs go (``folder``)."""

    name: str
    values: list[float]
    folder: Path
    samples: dict[str, Path]  # label -> sample folder
    specs: dict[str, dict[str, Any]]  # label -> its spec

    def overrides(self, label: str, level: float) -> dict[str, Any]:
        spec = self.specs[label]
        ctx = {"rig": spec.get("rig", "tumvi"), "scene": spec.get("scene", "room")}
        value = REGISTRY.level_value(self.name, level, ctx)
        return {self.name: list(value) if isinstance(value, tuple) else value}

    def render(self, level: float, progress: bool = True) -> dict[str, str]:
        """label -> the rendered folder of each sequence at this level (cached)."""
        from ffinit_core.eval.sweep import sweep_label
        from ffinit_core.sim.variants import render_variant, variant_spec

        out = {}
        for label, sample in self.samples.items():
            spec = variant_spec(sample, self.overrides(label, level))
            where = self.folder / "renders" / label / sweep_label(self.name, level)
            out[label] = str(render_variant(spec, where, progress))
        return out


def plan_world(out: Path, name: str, values: list[float], seqs: Iterable[str]) -> WorldPlan:
    """The sweep of name over values on the simulated sequences seqs (names or folders);
    DataError for a sequence without a spec, ConfigError (naming the parameter and its
    range) for a level outside the registry's plausible range on a sequence."""
    from ffinit_core.sim.spec import load_spec
    from ffinit_core.sim.variants import sample_folder

    samples, specs = {}, {}
    for seq in seqs:
        folder = sample_folder(seq)
        label = folder.resolve().name
        samples[label] = folder
        specs[label] = load_spec(folder / "spec.yaml")
    plan = WorldPlan(name, list(values), Path(out) / f"world_{name}", samples, specs)
    for label in samples:
        for v in plan.values:
            try:
                plan.overrides(label, v)
            except ConfigError as exc:
                raise ConfigError(f"world {name} on {label}", v, exc.expected) from None
    return plan
