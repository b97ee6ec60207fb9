"""The map's points and what each one runs: per twin group one reproduction ``Run`` over the
group's twins, each twin re-rendered at the point's world (a piece of it, cached by its
render hash), the model at the point's error scale.

Points with the same world and model on a group (a rig's default level in several sweeps,
the 2-D map's row and column through the defaults) share one run.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from reproduce.runs import Run

from ffinit_core.errors import ConfigError
from ffinit_core.sim.spec import load_spec
from ffinit_core.sim.variants import sample_folder, variant_spec
from ffinit_core.world import REGISTRY
from regime.levels import PAIR, SWEEP_BY_KEY, Sweep, model_name, world_overrides

#: The twins the map runs by default (>= 2 per group) and each rig's group.
TWINS = ("twin_room1", "twin_room2", "twin_V1_01", "twin_V1_02")
GROUP_OF_RIG = {"tumvi": "tumvi", "euroc": "euroc"}
#: Where the pieces start in a twin (s after its own start, as the reproduction's quick mode).
PIECE_OFFSET_S = 20.0
SEGMENT_S = 10.0
PAIR_KEY = "×".join(PAIR)


@dataclass(frozen=True)
class Point:
    """One point of the map: a sweep (or the pair) at one level (two for the pair)."""

    sweep: str
    levels: tuple[float, ...]

    @property
    def label(self) -> str:
        return f"{self.sweep}=" + ",".join(f"{v:g}" for v in self.levels)

    def model_level(self) -> float | None:
        keys = PAIR if self.sweep == PAIR_KEY else (self.sweep,)
        return next((v for k, v in zip(keys, self.levels, strict=True) if k == "model"), None)

    def world(self, rig: str) -> dict[str, Any]:
        keys = PAIR if self.sweep == PAIR_KEY else (self.sweep,)
        out: dict[str, Any] = {}
        for k, v in zip(keys, self.levels, strict=True):
            out.update(world_overrides(SWEEP_BY_KEY[k], v, rig))
        return out


def plan_points(params: Sequence[str], levels: int | None, pair: bool) -> list[Point]:
    """The 1-D points of the sweeps ``params`` (each at its first ``levels`` levels spread
    over its range: all of them when None) and, with ``pair``, the 2-D pair's grid."""
    out = []
    for key in params:
        out += [Point(key, (v,)) for v in pick(SWEEP_BY_KEY[key], levels)]
    if pair:
        a, b = (pick(SWEEP_BY_KEY[k], levels) for k in PAIR)
        out += [Point(PAIR_KEY, (u, v)) for u in a for v in b]
    return out


def pick(sweep: Sweep, n: int | None) -> tuple[float, ...]:
    """n of the sweep's levels, evenly spread and keeping both ends (all when None)."""
    vals = sweep.values()
    if n is None or n >= len(vals):
        return vals
    if n < 2:
        raise ConfigError("levels", n, "at least 2 levels per sweep")
    idx = sorted({round(i * (len(vals) - 1) / (n - 1)) for i in range(n)})
    return tuple(vals[i] for i in idx)


def parse_params(text: str | None) -> list[str]:
    """``--params noise,model`` -> sweep keys (ConfigError naming the known ones)."""
    if text is None:
        return list(SWEEP_BY_KEY)
    keys = [k.strip() for k in text.split(",") if k.strip()]
    bad = [k for k in keys if k not in SWEEP_BY_KEY]
    if bad or not keys:
        raise ConfigError("params", text, f"a comma list of {', '.join(SWEEP_BY_KEY)}")
    return keys


def twin_groups(twins: Iterable[str]) -> dict[str, tuple[str, ...]]:
    """group -> its twins, from each twin's rig (ConfigError for a twin of another rig)."""
    out: dict[str, list[str]] = {}
    for name in twins:
        rig = load_spec(sample_folder(name) / "spec.yaml").get("rig")
        if rig not in GROUP_OF_RIG:
            raise ConfigError("twins", name, "a TUM-VI or EuRoC twin (sample_data/twin_*)")
        out.setdefault(GROUP_OF_RIG[rig], []).append(name)
    return {g: tuple(v) for g, v in out.items()}


def piece(segments: int, offset: float = PIECE_OFFSET_S) -> tuple[float, float]:
    """(offset, duration) of the pieces: ``segments`` 10 s segments (+1 s for the last)."""
    return float(offset), SEGMENT_S * segments + 1.0


def _hash(obj: Any) -> str:
    return hashlib.sha1(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:10]


@dataclass(frozen=True)
class Variant:
    """One twin at one world, cut to the map's piece: rendered in ``folder/render``."""

    twin: str
    world: tuple[tuple[str, Any], ...]
    piece: tuple[float, float]

    def spec(self) -> dict[str, Any]:
        return variant_spec(sample_folder(self.twin), dict(self.world), self.piece)

    def folder(self, pieces: Path) -> Path:
        return pieces / self.twin / _hash([self.world, self.piece])


@dataclass(frozen=True)
class GroupRun:
    """What a point runs on one group: the reproduction run and its twins' variants."""

    run: Run
    variants: tuple[Variant, ...]


def group_run(point: Point, group: str, twins: tuple[str, ...], segments: int,
              methods: tuple[str, ...], track: bool,
              offset: float = PIECE_OFFSET_S) -> GroupRun:  # fmt: skip
    """The run of a point on a group (named by its world, model, piece and twins: the same
    configuration from another point is the same run)."""
    rig = next(r for r, g in GROUP_OF_RIG.items() if g == group)
    world = tuple(sorted((k, tuple(v) if isinstance(v, list) else v)
                         for k, v in point.world(rig).items()))  # fmt: skip
    model = model_name(point.model_level())
    pc = piece(segments, offset)
    variants = tuple(Variant(t, world, pc) for t in twins)
    key = [world, model, pc, twins, _registry_world(rig)] + (["tracked"] if track else [])
    name = f"{group}-{_hash(key)}"
    run = Run(name, group, methods, model=model.removeprefix("emulator:"),
              segment_s=SEGMENT_S, track=track)  # fmt: skip
    return GroupRun(run, variants)


def _registry_world(rig: str) -> str:
    """A hash of the registry's world values for a rig's room twins (a changed default is
    a new run, as it is a new render)."""
    from ffinit_core.world import SIM_AREAS

    return _hash(REGISTRY.values(SIM_AREAS, {"rig": rig, "scene": "room"}))


#: Frames of a variant whose corners are counted (its texture supply, as measured).
STAT_FRAMES = 10


def texture_supply(render: Path, frames: int = STAT_FRAMES) -> dict[str, float]:
    """The tracker's texture supply in a rendered variant, measured as image_statistics.py
    measures the real clip: FAST-20 corners per cell of its 5 x 5 grid (median over the
    first frames) and the fraction of sparse cells (< 10 corners); the mean grey level."""
    import numpy as np
    from image_statistics import GRID, corners, sparse_fraction

    from ffinit_core.io.asl import read_sequence

    seq = read_sequence(render)
    n = min(frames, len(seq.frames))
    images = [seq.frames.load_image(i) for i in range(n)]
    pts = [corners(im) for im in images]
    h, w = images[0].shape[:2]
    return {"corners_per_cell": float(np.median([p.shape[0] for p in pts])) / GRID**2,
            "sparse_cells": float(np.mean([sparse_fraction(p, w, h) for p in pts])),
            "mean_grey": float(np.mean([im.mean() for im in images]))}  # fmt: skip


def variant_stats(folder: Path) -> dict[str, float] | None:
    """The variant's texture supply (folder/image_stats.json, measured once while its
    frames exist; None when they are gone and it was never measured)."""
    import json

    from ffinit_core.io.atomic import write_text_atomic

    path = folder / "image_stats.json"
    if path.is_file():
        return json.loads(path.read_text())
    if not (folder / "render" / "mav0").is_dir():
        return None
    got = texture_supply(folder / "render")
    write_text_atomic(path, json.dumps(got) + "\n")
    return got
