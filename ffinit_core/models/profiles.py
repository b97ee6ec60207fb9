"""Error profiles of the point-map emulator (DESIGN §8): named parameter sets.

``perfect`` has no error at all (and masks cells whose depth interpolation would straddle a
depth edge, so it stays exact); ``vggt`` and ``pi3`` are calibrated against the paper's
linear-stage tables by ``benchmarks/calibrate_emulator.py`` (see docs/emulator.md). Users
override any field with a dict or a YAML file: ``resolve_profile("vggt", {"pose_rot_deg": 2})``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import yaml

from ffinit_core.errors import ConfigError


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
    """

    name: str = "custom"
    intrinsics: bool = True
    pose_rot_deg: float = 0.0
    pose_trans_rel: float = 0.0
    depth_smooth: float = 0.0
    depth_smooth_shared: float = 0.5
    smooth_cells: int = 4
    depth_noise: float = 0.0
    focal_err: float = 0.0
    scale_log_std: float = 1.0
    edge_rel: float = 0.05
    mask_edges: bool = False
    flying_conf: float = 0.6
    sky_depth_factor: float = 3.0
    sky_conf: float = 0.08
    conf_gain: float = 4.0
    conf_floor: float = 0.02
    grad_ref: float = 150.0
    blur_pose_gain: float = 0.0
    blur_depth_px: float = 0.0
    sky_pass_rate: float = 0.0
    head_rot_deg: float = 0.0
    head_trans_rel: float = 0.0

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


PROFILES: dict[str, EmulatorProfile] = {
    "perfect": EmulatorProfile(name="perfect", mask_edges=True, scale_log_std=1.0),
    # VGGT: no intrinsics input. Calibrated on room1 (benchmarks/calibrate_emulator.py,
    # docs/emulator.md) to the paper's TUM-VI linear stage. Depth errors along a pixel's own
    # ray are invisible to the linear system; pose and focal errors drive its error, and
    # per-frame rotation errors above ~0.05 deg already push the FF reprojection residual
    # over its 0.55 px acceptance threshold. On room1 the sample's IMU biases (zero-bias
    # linearization) alone give a perfect model 2.1 deg / 0.34 m/s / 28 %.
    # The image-dependent errors follow the paper's statements (docs/emulator.md "Errors that
    # follow the image"); they act only on sequences rendered with image formation / sky.
    # blur_pose_gain is calibrated once (issue 14 part 4) on twin_room1 (TUM-VI room1's whole
    # motion with image formation) against the paper's FF success rate: 1.0 let 130 of 277
    # windows fail nl.residual (success 44 % against 94.7 %), 0.25 gives 86 % (vggt) and 92 %
    # (pi3, paper 92.0 %) with the linear errors in their bands (docs/emulator.md,
    # "Calibration with image formation"); then frozen. blur_depth_px and sky_pass_rate are
    # chosen, not fitted (the linear and FF stages do not see depth along a ray).
    "vggt": EmulatorProfile(
        name="vggt",
        intrinsics=False,
        pose_rot_deg=0.04,
        pose_trans_rel=0.0008,
        depth_smooth=0.03,
        depth_noise=0.01,
        focal_err=0.003,
        blur_pose_gain=0.25,
        blur_depth_px=4.0,
        sky_pass_rate=0.3,
        # the camera head (LC's poses): calibrated on room1 against the paper's "LC (1s)" row
        # by benchmarks/calibrate_lc_head.py (docs/emulator.md); the maps above are not
        # affected by it.
        head_rot_deg=0.3,
        head_trans_rel=0.0035,
    ),
    # pi3X: takes the intrinsics (no focal error), smaller pose errors
    "pi3": EmulatorProfile(
        name="pi3",
        intrinsics=True,
        pose_rot_deg=0.02,
        pose_trans_rel=0.0003,
        depth_smooth=0.01,
        depth_noise=0.005,
        blur_pose_gain=0.25,
        blur_depth_px=4.0,
        sky_pass_rate=0.3,
    ),
}


def resolve_profile(
    profile: str | EmulatorProfile, overrides: dict[str, Any] | str | Path | None = None
) -> EmulatorProfile:
    """A named or given profile with overrides from a dict or a YAML file applied."""
    if isinstance(profile, EmulatorProfile):
        base = profile
    else:
        name = profile.removeprefix("emulator:")
        if name not in PROFILES:
            raise ConfigError("model", profile, f"an emulator profile: {', '.join(PROFILES)}")
        base = PROFILES[name]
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
