"""The simulator spec: defaults, validation, reading from YAML.

Spec (dict or YAML), every key optional::

    name: room1         rig: tumvi | euroc       scene: room | lowtex | repetitive | outdoor
    duration_s: 3.0
    trajectory: {type: handheld, seed: 0} | {type: replay, gt_file: PATH, start_s: 0.0}
    imu: {noise: true, initial_bias: true, bias_walk: true, bias_scale: 1.0}
    seeds: {motion: 0, imu: 0, scene: 0}

The normalized spec (``normalize_spec``) is what a sequence's spec.yaml holds; normalizing
it again changes nothing. ``imu.bias_scale`` multiplies the size range of the initial biases
(DESIGN §8's raw-sensor range at 1.0; sim/imu_synth.py).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import yaml

from ffinit_core.errors import ConfigError, DataError
from ffinit_core.sim.rigs import RIGS
from ffinit_core.sim.scene import SCENES

DEFAULT_SPEC: dict[str, Any] = {
    "name": "sim",
    "rig": "tumvi",
    "scene": "room",
    "duration_s": 3.0,
    "trajectory": {"type": "handheld"},
    "imu": {"noise": True, "initial_bias": True, "bias_walk": True, "bias_scale": 1.0},
    "seeds": {"motion": 0, "imu": 0, "scene": 0},
}
_TOP_KEYS = set(DEFAULT_SPEC)


def load_spec(path: Path | str) -> dict[str, Any]:
    """Read a spec YAML file (a mapping)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, None, "a simulator spec YAML file", "no such file")
    try:
        spec = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        line = getattr(getattr(exc, "problem_mark", None), "line", None)
        raise DataError(path, None if line is None else line + 1, "valid YAML") from None
    if not isinstance(spec, dict):
        raise DataError(path, None, "a YAML mapping (name, rig, scene, duration_s, ...)")
    return spec


def normalize_spec(spec: dict[str, Any]) -> dict[str, Any]:
    """Defaults filled in and every value checked (ConfigError names the bad key)."""
    if not isinstance(spec, dict):
        raise ConfigError("spec", type(spec).__name__, "a mapping")
    unknown = set(spec) - _TOP_KEYS
    if unknown:
        raise ConfigError("spec", sorted(unknown), f"keys among {sorted(_TOP_KEYS)}")
    out = copy.deepcopy(DEFAULT_SPEC)
    for key in ("name", "rig", "scene", "duration_s"):
        if key in spec:
            out[key] = spec[key]
    for key in ("imu", "seeds"):
        sub = spec.get(key) or {}
        if not isinstance(sub, dict) or set(sub) - set(out[key]):
            raise ConfigError(key, sub, f"a mapping with keys among {sorted(out[key])}")
        out[key].update(sub)
    traj = dict(spec.get("trajectory") or {"type": "handheld"})
    if out["rig"] not in RIGS:
        raise ConfigError("rig", out["rig"], f"one of {list(RIGS)}")
    if out["scene"] not in SCENES:
        raise ConfigError("scene", out["scene"], f"one of {list(SCENES)}")
    try:
        out["duration_s"] = float(out["duration_s"])
    except (TypeError, ValueError):
        raise ConfigError("duration_s", out["duration_s"], "a number of seconds") from None
    if not 0.5 <= out["duration_s"] <= 600:
        raise ConfigError("duration_s", out["duration_s"], "between 0.5 and 600 s")
    for key in ("noise", "initial_bias", "bias_walk"):
        if not isinstance(out["imu"][key], bool):
            raise ConfigError(f"imu.{key}", out["imu"][key], "true or false")
    scale = out["imu"]["bias_scale"]
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not 0 <= scale <= 10:
        raise ConfigError("imu.bias_scale", scale, "a number between 0 and 10")
    out["imu"]["bias_scale"] = float(scale)
    for key, val in out["seeds"].items():
        if isinstance(val, bool) or not isinstance(val, int) or val < 0:
            raise ConfigError(f"seeds.{key}", val, "a non-negative integer")
    kind = traj.get("type", "handheld")
    if kind == "handheld":
        if "seed" in traj:
            out["seeds"]["motion"] = int(traj.pop("seed"))
        if set(traj) - {"type"}:
            raise ConfigError("trajectory", traj, "{type: handheld, seed: N}")
        out["trajectory"] = {"type": "handheld", "seed": out["seeds"]["motion"]}
    elif kind == "replay":
        if "gt_file" not in traj or set(traj) - {"type", "gt_file", "start_s"}:
            raise ConfigError("trajectory", traj, "{type: replay, gt_file: PATH, start_s: S}")
        out["trajectory"] = {
            "type": "replay",
            "gt_file": str(traj["gt_file"]),
            "start_s": float(traj.get("start_s", 0.0)),
        }
    else:
        raise ConfigError("trajectory.type", kind, "handheld or replay")
    out["name"] = str(out["name"])
    return out
