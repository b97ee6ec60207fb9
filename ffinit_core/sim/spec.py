"""The simulator spec: defaults, validation, reading from YAML.

Spec (dict or YAML), every key optional::

    name: room1         rig: tumvi | euroc | d455
    scene: room | lowtex | repetitive | outdoor | office | printer | lift | outdoor_far | open_sky
    duration_s: 3.0
    trajectory: {type: handheld, seed: 0} | {type: replay, gt_file: PATH, start_s: 0.0}
              | {type: figure_eight, seed: 0, size_m: [0.6, 0.3], period_s: 4.0,
                 pitch_deg: 0.0, yaw_amp_deg: 25.0}
    imu: {noise: true, initial_bias: true, bias_walk: true, bias_scale: 1.0}
    image: {enabled: false} | {enabled: true, exposure: auto, blur: true, noise: true, ...}
    seeds: {motion: 0, imu: 0, scene: 0, image: 0}

The normalized spec (``normalize_spec``) is what a sequence's spec.yaml holds; normalizing
it again changes nothing. ``imu.bias_scale`` multiplies the size range of the initial biases
(DESIGN §8's raw-sensor range at 1.0; sim/imu_synth.py).

``image`` is the image formation (sim/imaging.py). Absent or ``enabled: false``: the
renderer's noise-free instantaneous image, as before it existed. ``enabled: true`` fills
every key left out from the rig's defaults (``Rig.imaging``) and the scene's light
(``scene.SCENE_LIGHT``); the keys are listed in ``IMAGE_KEYS``.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import yaml

from ffinit_core.errors import ConfigError, DataError
from ffinit_core.sim.rigs import RIGS, get_rig
from ffinit_core.sim.scene import SCENE_LIGHT, SCENES

DEFAULT_SPEC: dict[str, Any] = {
    "name": "sim",
    "rig": "tumvi",
    "scene": "room",
    "duration_s": 3.0,
    "trajectory": {"type": "handheld"},
    "imu": {"noise": True, "initial_bias": True, "bias_walk": True, "bias_scale": 1.0},
    "image": {"enabled": False},
    "seeds": {"motion": 0, "imu": 0, "scene": 0, "image": 0},
}
_TOP_KEYS = set(DEFAULT_SPEC)

#: Keys of the image section: (kind, lower bound, upper bound) of each, and what it means.
IMAGE_KEYS: dict[str, tuple[str, float, float, str]] = {
    "exposure": ("choice", 0, 0, "auto (follows the scene's brightness) or fixed"),
    "exposure_ms": ("num", 0.001, 1000.0, "fixed mode: the exposure time [ms]"),
    "gain": ("num", 1.0, 64.0, "fixed mode: the sensor gain"),
    "ref_exposure_ms": ("num", 0.001, 1000.0, "exposure at which the render's grey levels "
                        "are read as they are (unit gain, light 1) [ms]"),
    "min_exposure_ms": ("num", 0.001, 1000.0, "auto: shortest exposure [ms]"),
    "max_exposure_ms": ("num", 0.001, 1000.0, "auto: longest exposure [ms]; then gain"),
    "max_gain": ("num", 1.0, 64.0, "auto: largest gain"),
    "ae_target": ("num", 1.0, 254.0, "auto: mean grey level aimed at"),
    "ae_speed": ("num", 0.01, 1.0, "auto: fraction of the log brightness error corrected "
                 "per frame"),
    "light": ("num", 1e-3, 1e3, "scene brightness relative to the rig's indoor reference"),
    "blur": ("bool", 0, 0, "motion blur: integrate the exposure along the trajectory"),
    "blur_step_px": ("num", 0.1, 10.0, "largest image motion between blur samples [px]"),
    "blur_max_renders": ("int", 1, 32, "ray-cast sub-frames per frame at most"),
    "noise": ("bool", 0, 0, "Poisson-Gaussian sensor noise"),
    "electrons_per_dn": ("num", 0.1, 1e5, "photo-electrons per grey level at unit gain"),
    "read_noise_dn": ("num", 0.0, 50.0, "read noise std at unit gain [grey levels]"),
    "vignetting": ("num", 0.0, 8.0, "exponent k of the falloff cos(field angle)^k"),
}  # fmt: skip


def load_spec(path: Path | str) -> dict[str, Any]:
    """Read a spec YAML file (a mapping)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, None, "a simulator spec YAML file", "no such file")
    try:
        spec = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(path, None, "a readable text file (simulator spec)", str(exc)) from None
    except RecursionError:
        raise DataError(path, None, "YAML nested a few levels deep", "deeper") from None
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
    traj = spec.get("trajectory") or {"type": "handheld"}
    if not isinstance(traj, dict):
        raise ConfigError("trajectory", traj, "a mapping {type: handheld | replay | figure_eight}")
    traj = dict(traj)
    if out["rig"] not in RIGS:
        raise ConfigError("rig", out["rig"], f"one of {list(RIGS)}")
    if out["scene"] not in SCENES:
        raise ConfigError("scene", out["scene"], f"one of {list(SCENES)}")
    out["image"] = normalize_image(spec.get("image"), out["rig"], out["scene"])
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
            seed = traj.pop("seed")
            if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
                raise ConfigError("trajectory.seed", seed, "a non-negative integer")
            out["seeds"]["motion"] = seed
        if set(traj) - {"type"}:
            raise ConfigError("trajectory", traj, "{type: handheld, seed: N}")
        out["trajectory"] = {"type": "handheld", "seed": out["seeds"]["motion"]}
    elif kind == "figure_eight":
        out["trajectory"] = _figure_eight(traj, out["seeds"])
    elif kind == "replay":
        if "gt_file" not in traj or set(traj) - {"type", "gt_file", "start_s"}:
            raise ConfigError("trajectory", traj, "{type: replay, gt_file: PATH, start_s: S}")
        start_s = traj.get("start_s", 0.0)
        if not _is_num(start_s) or not 0 <= start_s < 1e6:
            raise ConfigError("trajectory.start_s", start_s, "a number of seconds >= 0")
        if not isinstance(traj["gt_file"], str) or not traj["gt_file"]:
            raise ConfigError("trajectory.gt_file", traj["gt_file"], "a file path")
        out["trajectory"] = {
            "type": "replay",
            "gt_file": traj["gt_file"],
            "start_s": float(start_s),
        }
    else:
        raise ConfigError("trajectory.type", kind, "handheld, replay or figure_eight")
    out["name"] = str(out["name"])
    return out


#: Defaults of the figure-eight trajectory (sim/trajectory.py figure_eight).
FIGURE_EIGHT = {"size_m": [0.6, 0.3], "period_s": 4.0, "pitch_deg": 0.0, "yaw_amp_deg": 25.0}


def _figure_eight(traj: dict[str, Any], seeds: dict[str, int]) -> dict[str, Any]:
    if "seed" in traj:
        seeds["motion"] = traj.pop("seed")
        motion = seeds["motion"]
        if isinstance(motion, bool) or not isinstance(motion, int) or motion < 0:
            raise ConfigError("trajectory.seed", seeds["motion"], "a non-negative integer")
    if set(traj) - {"type", *FIGURE_EIGHT}:
        raise ConfigError("trajectory", traj, f"figure_eight keys among {sorted(FIGURE_EIGHT)}")
    out: dict[str, Any] = {"type": "figure_eight", "seed": seeds["motion"]}
    size = traj.get("size_m", FIGURE_EIGHT["size_m"])
    if (
        not isinstance(size, (list, tuple))
        or len(size) != 2
        or not all(_is_num(v) and 0.01 <= v <= 20 for v in size)
    ):
        raise ConfigError("trajectory.size_m", size, "[lateral, vertical] in 0.01..20 m")
    out["size_m"] = [float(v) for v in size]
    for key, lo, hi in (("period_s", 0.5, 60.0), ("pitch_deg", -80, 80), ("yaw_amp_deg", 0, 90)):
        val = traj.get(key, FIGURE_EIGHT[key])
        if not _is_num(val) or not lo <= val <= hi:
            raise ConfigError(f"trajectory.{key}", val, f"a number in {lo}..{hi}")
        out[key] = float(val)
    return out


def _is_num(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float))


def normalize_image(image: Any, rig: str, scene: str) -> dict[str, Any]:
    """The image section checked, with the rig's and the scene's defaults filled in when
    it is enabled (``True`` / ``False`` are shorthands for ``{enabled: ...}``)."""
    if image is None:
        image = {}
    if isinstance(image, bool):
        image = {"enabled": image}
    if not isinstance(image, dict):
        raise ConfigError("image", image, "a mapping (enabled, exposure, blur, noise, ...)")
    unknown = set(image) - {"enabled", *IMAGE_KEYS}
    if unknown:
        raise ConfigError("image", sorted(unknown), f"keys among {sorted(IMAGE_KEYS)}")
    enabled = image.get("enabled", False)
    if not isinstance(enabled, bool):
        raise ConfigError("image.enabled", enabled, "true or false")
    out: dict[str, Any] = {"enabled": enabled}
    given = {k: v for k, v in image.items() if k != "enabled"}
    if enabled:
        d = get_rig(rig).imaging
        defaults = {
            "exposure": d.exposure,
            "exposure_ms": d.ref_exposure_ms,
            "gain": 1.0,
            "ref_exposure_ms": d.ref_exposure_ms,
            "min_exposure_ms": d.min_exposure_ms,
            "max_exposure_ms": d.max_exposure_ms,
            "max_gain": d.max_gain,
            "ae_target": d.ae_target,
            "ae_speed": 0.5,
            "light": SCENE_LIGHT.get(scene, 1.0),
            "blur": True,
            "blur_step_px": 1.0,
            "blur_max_renders": 4,
            "noise": True,
            "electrons_per_dn": d.electrons_per_dn,
            "read_noise_dn": d.read_noise_dn,
            "vignetting": d.vignetting,
        }
        given = {**defaults, **given}
    for key in IMAGE_KEYS:
        if key in given:
            out[key] = _image_value(key, given[key])
    if enabled and out["min_exposure_ms"] > out["max_exposure_ms"]:
        raise ConfigError(
            "image.min_exposure_ms", out["min_exposure_ms"], "<= image.max_exposure_ms"
        )
    frame_ms = 1000.0 / get_rig(rig).camera_rate_hz
    for key in ("exposure_ms", "max_exposure_ms"):
        if out.get(key, 0.0) > frame_ms:
            raise ConfigError(f"image.{key}", out[key], f"<= the frame period {frame_ms:g} ms")
    return out


def _image_value(key: str, val: Any) -> Any:
    kind, lo, hi, what = IMAGE_KEYS[key]
    if kind == "choice":
        if val not in ("auto", "fixed"):
            raise ConfigError(f"image.{key}", val, "auto or fixed")
        return val
    if kind == "bool":
        if not isinstance(val, bool):
            raise ConfigError(f"image.{key}", val, "true or false")
        return val
    if kind == "int":
        if isinstance(val, bool) or not isinstance(val, int) or not lo <= val <= hi:
            raise ConfigError(f"image.{key}", val, f"an integer in {lo:g}..{hi:g} ({what})")
        return int(val)
    if not _is_num(val) or not lo <= val <= hi:
        raise ConfigError(f"image.{key}", val, f"a number in {lo:g}..{hi:g} ({what})")
    return float(val)
