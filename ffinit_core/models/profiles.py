"""Error profiles of the point-map emulator (DESIGN §8): named parameter sets.

``perfect`` has no error at all (and masks cells whose depth interpolation would straddle a
depth edge, so it stays exact); ``vggt`` and ``pi3`` are calibrated against the paper's
linear-stage tables by ``benchmarks/calibrate_emulator.py`` (see docs/emulator.md). Every
value is the calibration registry's (ffinit_core/world, ``emulator.*``: the defaults under
scope "*", a profile's own values under its name). Users override any field with a dict or
a YAML file: ``resolve_profile("vggt", {"pose_rot_deg": 2})``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import yaml

from ffinit_core.errors import ConfigError
from ffinit_core.world import REGISTRY
from ffinit_core.world.registry import PROFILES as REGISTRY_PROFILES


def _default(field: str):
    """The registry's value of emulator.<field> for every profile ("*")."""
    return REGISTRY.value(f"emulator.{field}")


@dataclass(frozen=True)
class EmulatorProfile:
    """Parameters of the emulated model's errors. Rotations in degrees, the rest relative.

    pose_rot_deg: std of the per-frame rotation error of frames 1..N-1 (frame 0 is the map's
      reference, exact by construction); pose_trans_rel: std of their translation error as a
      fraction of the window's mean scene depth.
    depth_smooth: std of the low-frequency relative depth error (a field on a coarse grid of
      smooth_cells x smooth_cells, upsampled); depth_smooth_shared: the fraction of that field
      shared by all frames of the window.
    depth_noise: std of the per-cell relative depth noise (doubled on textureless cells).
    focal_err: std of the relative focal error of models that do not take intrinsics.
    scale_log_std: spread of the arbitrary scale before normalisation by mean distance.
    edge_rel: relative inverse-depth step across a 3x3 raw neighbourhood that marks a depth
      edge; mask_edges: drop such cells (perfect) instead of keeping them as flying pixels.
    flying_conf: confidence factor of flying pixels; sky_depth_factor: sky gets
      this x the largest scene depth; sky_conf: sky confidence 1 + U(0, sky_conf).
    conf_gain: confidence = 1 + conf_gain * texture, texture in [conf_floor, 1] from the
      image gradient (grad_ref = 3x3 Sobel magnitude, 0..255 images, of full texture).
    blur_pose_gain: a frame's pose error grows with its motion during the exposure (read
      from the sequence's image_formation.csv, sim/imaging.py): the rotation and the
      translation of the camera over the exposure, / sqrt(12) (the std of a pose anywhere
      in the exposure), times this gain, add in quadrature to pose_rot_deg / pose_trans_rel.
    blur_depth_px: image blur (median motion during the exposure, px) at which a frame's
      smooth and fine depth errors double (factor 1 + blur / blur_depth_px; 0: no effect).
    sky_pass_rate: fraction of a frame's sky cells whose confidence passes any threshold up
      to 1 + conf_gain / 2 (the model's open-sky failure: confident, finite, wrong depth), in
      coherent blobs; the others keep 1 + U(0, sky_conf).
    head_rot_deg, head_trans_rel: the camera head's own per-frame pose error of frames
      1..N-1 (degrees; fraction of the mean scene depth), on top of the maps' pose error:
      only the reported camera poses carry it (``meta["R_C0_Ci"]``, ``["p_C0_Ci"]``, LC's
      input), the point maps do not. VGGT's camera head is an output separate from its
      point head.
    drift_rot_deg, drift_lin_rel, drift_quad_rel: the window's smooth trajectory drift
      (models/pose_errors.py), an error an IMU cannot tell from its biases: std per axis of
      its rotation at the window's last keyframe (deg, growing linearly, in the camera's
      frame), and of its position there (fraction of the mean scene depth) from a constant
      velocity and from a constant camera-frame acceleration.
    """

    name: str = "custom"
    intrinsics: bool = _default("intrinsics")
    pose_rot_deg: float = _default("pose_rot_deg")
    pose_trans_rel: float = _default("pose_trans_rel")
    depth_smooth: float = _default("depth_smooth")
    depth_smooth_shared: float = _default("depth_smooth_shared")
    smooth_cells: int = _default("smooth_cells")
    depth_noise: float = _default("depth_noise")
    focal_err: float = _default("focal_err")
    scale_log_std: float = _default("scale_log_std")
    edge_rel: float = _default("edge_rel")
    mask_edges: bool = _default("mask_edges")
    flying_conf: float = _default("flying_conf")
    sky_depth_factor: float = _default("sky_depth_factor")
    sky_conf: float = _default("sky_conf")
    conf_gain: float = _default("conf_gain")
    conf_floor: float = _default("conf_floor")
    grad_ref: float = _default("grad_ref")
    blur_pose_gain: float = _default("blur_pose_gain")
    blur_depth_px: float = _default("blur_depth_px")
    sky_pass_rate: float = _default("sky_pass_rate")
    head_rot_deg: float = _default("head_rot_deg")
    head_trans_rel: float = _default("head_trans_rel")
    drift_rot_deg: float = _default("drift_rot_deg")
    drift_lin_rel: float = _default("drift_lin_rel")
    drift_quad_rel: float = _default("drift_quad_rel")

    def with_overrides(self, overrides: dict[str, Any] | None) -> EmulatorProfile:
        if not overrides:
            return self
        names = {f.name for f in fields(self)}
        for key in overrides:
            if key not in names:
                raise ConfigError(
                    f"emulator.{key}", overrides[key], f"one of {sorted(names - {'name'})}"
                )
        rate = overrides.get("sky_pass_rate", self.sky_pass_rate)
        if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not 0 <= rate <= 1:
            raise ConfigError("emulator.sky_pass_rate", rate, "a fraction in 0..1")
        return dataclasses.replace(self, **overrides)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _profile(name: str) -> EmulatorProfile:
    """The named profile: every field the registry gives that profile its own value for."""
    own = {
        f.name: REGISTRY.value(f"emulator.{f.name}", {"profile": name})
        for f in fields(EmulatorProfile)
        if REGISTRY.has(f"emulator.{f.name}", name)
    }
    return EmulatorProfile(name=name, **own)


#: perfect: no error (edge cells dropped, so it stays exact); vggt and pi3: the registry's
#: values (fitted ones: to the paper's TUM-VI linear stage on room1, FF's success rate on
#: twin_room1 and LC (1s) on room1; docs/emulator.md).
PROFILES: dict[str, EmulatorProfile] = {name: _profile(name) for name in REGISTRY_PROFILES}


#: The fields that are error magnitudes (stds, gains on an error): what an error scale
#: multiplies (``scaled``); switches, thresholds, confidences and rates are left as they are.
ERROR_FIELDS = (
    "pose_rot_deg", "pose_trans_rel", "depth_smooth", "depth_noise", "focal_err",
    "blur_pose_gain", "head_rot_deg", "head_trans_rel",
    "drift_rot_deg", "drift_lin_rel", "drift_quad_rel",
)  # fmt: skip
#: ``<profile>@<scale>``: the profile with its error magnitudes times scale (model quality).
SCALE_SEP = "@"


def scaled(profile: EmulatorProfile, factor: float) -> EmulatorProfile:
    """The profile with every error magnitude (ERROR_FIELDS) times factor, named
    ``<name>@<factor>``: a better (factor < 1) or worse model of the same kind."""
    if isinstance(factor, bool) or not isinstance(factor, int | float) or not 0 <= factor <= 10:
        raise ConfigError("model error scale", factor, "a number in 0..10 (1: the profile)")
    changes = {f: getattr(profile, f) * float(factor) for f in ERROR_FIELDS}
    return dataclasses.replace(profile, name=f"{profile.name}{SCALE_SEP}{factor:g}", **changes)


def split_scale(name: str) -> tuple[str, float | None]:
    """``"vggt@1.5"`` -> ("vggt", 1.5); ``"vggt"`` -> ("vggt", None); ConfigError for a
    scale that is not a number."""
    base, sep, text = name.partition(SCALE_SEP)
    if not sep:
        return name, None
    try:
        return base, float(text)
    except ValueError:
        raise ConfigError("model", name, "<profile>@<error scale>, e.g. vggt@1.5") from None


def resolve_profile(
    profile: str | EmulatorProfile, overrides: dict[str, Any] | str | Path | None = None
) -> EmulatorProfile:
    """A named or given profile with overrides from a dict or a YAML file applied."""
    if isinstance(profile, EmulatorProfile):
        base = profile
    else:
        name, factor = split_scale(profile.removeprefix("emulator:"))
        if name not in PROFILES:
            raise ConfigError("model", profile, f"an emulator profile: {', '.join(PROFILES)}")
        base = PROFILES[name] if factor is None else scaled(PROFILES[name], factor)
    if isinstance(overrides, (str, Path)):
        path = Path(overrides)
        try:
            overrides = yaml.safe_load(path.read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ConfigError(
                "emulator profile", str(path), f"a readable YAML file ({exc})"
            ) from exc
        if not isinstance(overrides, dict):
            raise ConfigError("emulator profile", str(path), "a YAML mapping of field: value")
    return base.with_overrides(overrides)
