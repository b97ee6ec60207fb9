"""All parameters of one initialization attempt, with the dataset profiles of DESIGN.md §5.

``InitConfig.for_dataset("tumvi", K=50)`` gives the TUM-VI defaults with an override;
``describe()`` prints every field with its unit and meaning; ``validate()`` rejects bad
values with a ConfigError naming the parameter; ``to_yaml`` / ``from_yaml`` round-trip.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import yaml

from ffinit_core.errors import ConfigError


def _f(default: Any, doc: str, unit: str = "") -> Any:
    return field(default=default, metadata={"doc": doc, "unit": unit})


@dataclass(frozen=True)
class InitConfig:
    # --- attempt ---
    method: str = _f("ff", "ff (feature-free VI-BA), sc (scale-constrained VI-BA) or dongsi")
    model: str = _f("vggt", "point-map model: emulator profile (perfect, vggt, pi3) or real model")
    seed: int = _f(0, "seed of RANSAC and of the emulator's model errors")
    bias: str = _f("zero", "IMU bias linearization point: zero (paper) or truth (diagnosis)")
    dataset: str = _f("tumvi", "dataset profile the thresholds come from: tumvi or euroc")
    # --- window and keyframes ---
    window_s: float = _f(0.5, "window length L", "s")
    keyframes: int = _f(5, "keyframes N spread uniformly over the window, first and last kept")
    min_rotation_deg: float = _f(10.0, "excitation gate: integrated gyro rotation", "deg")
    max_imu_gap_s: float = _f(0.05, "largest gap between IMU samples inside the window", "s")
    # --- sampling ---
    conf_threshold: float = _f(1.1, "drop point-map cells with confidence below this")
    K: int = _f(100, "samples per frame (one per patch)")
    min_samples: int = _f(50, "fewest samples over all frames")
    # --- linear system and RANSAC ---
    gravity: float = _f(9.81, "gravity magnitude", "m/s^2")
    rank_rtol: float = _f(1e-9, "singular value / largest below this counts as rank loss")
    max_cond_block: float = _f(1e8, "largest condition number of the [s, v] block")
    ransac: bool = _f(True, "run RANSAC before the final solve")
    ransac_iterations: int = _f(200, "RANSAC hypotheses")
    ransac_samples_per_frame: int = _f(10, "samples of every frame in one hypothesis")
    ransac_threshold: float = _f(0.03, "inlier if unweighted 2-row residual norm below this")
    ransac_select: str = _f("inliers", "inliers (most inliers) or residual (paper Alg. 1)")
    ransac_early_stop: float = _f(0.95, "stop early above this inlier ratio")
    ransac_min_inlier_ratio: float = _f(0.5, "fail lin.ransac_inliers below this inlier ratio")
    max_linear_residual: float = _f(0.1, "post-check: mean weighted residual, RANSAC inlier rows")
    gravity_norm_tol: float = _f(1e-3, "post-check: | |g| - 9.81 |", "m/s^2")
    # --- refinement ---
    grid_n: int = _f(3, "regional scale grid n x n (1..5)")
    smoothness_weight: float = _f(100.0, "weight of s_j - s_l between 4-neighbour regions")
    scale_prior_sigma: float | None = _f(None, "optional prior on every scale around its start")
    scale_init: str = _f("linear", "linear (start from the linear scale) or constant")
    scale_init_value: float = _f(1.0, "start value when scale_init = constant")
    robust_loss: str = _f("cauchy", "cauchy or huber (per row, Scalar reweighting)")
    robust_k: float = _f(1.0, "robust loss parameter", "px")
    sigma_px: float = _f(1.0, "reprojection noise on the model grid", "px")
    prior_yaw_pos_sigma: float = _f(1e-5, "prior on keyframe 0 yaw (rad) and position (m)")
    prior_bg_sigma: float = _f(0.05, "prior on b_g", "rad/s")
    prior_ba_sigma: float = _f(0.1, "prior on b_a", "m/s^2")
    lm_max_iterations: int = _f(100, "Levenberg-Marquardt iterations")
    lm_rel_tol: float = _f(1e-5, "convergence: relative cost decrease")
    max_reproj_residual_px: float = _f(0.55, "fail nl.residual above this mean residual", "px")
    max_scale_std: float = _f(0.5, "fail nl.scale_spread above this std of the scales")
    covariance_inflation: float = _f(1.0, "factor on the covariance (OpenVINS-style, 1 = none)")
    # --- features (sc, dongsi) ---
    klt_max_features: int = _f(200, "features detected in the first keyframe")
    klt_min_track_length: int = _f(3, "keyframes a track must reach")
    klt_fb_threshold_px: float = _f(1.0, "forward-backward check", "px")
    min_tracks: int = _f(15, "fewest tracks for sc / dongsi")
    min_parallax_deg: float = _f(0.5, "dongsi: median feature parallax over the window", "deg")

    # ------------------------------------------------------------------
    @classmethod
    def for_dataset(cls, dataset: str, **overrides: Any) -> InitConfig:
        """Defaults of a dataset profile (tumvi | euroc) with overrides applied and checked."""
        if dataset not in DATASET_PROFILES:
            raise ConfigError("dataset", dataset, f"one of {sorted(DATASET_PROFILES)}")
        values = {"dataset": dataset, **DATASET_PROFILES[dataset], **overrides}
        return cls.from_dict(values)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> InitConfig:
        names = {f.name for f in fields(cls)}
        for key in values:
            if key not in names:
                raise ConfigError(key, values[key], "a known parameter (see InitConfig.describe())")
        cfg = cls(**values)
        cfg.validate()
        return cfg

    def replace(self, **changes: Any) -> InitConfig:
        cfg = dataclasses.replace(self, **changes)
        cfg.validate()
        return cfg

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_yaml(self, path: Path | str | None = None) -> str:
        text = yaml.safe_dump(self.to_dict(), sort_keys=False)
        if path is not None:
            from ffinit_core.io.atomic import write_text_atomic

            write_text_atomic(Path(path), text)
        return text

    @classmethod
    def from_yaml(cls, path: Path | str) -> InitConfig:
        path = Path(path)
        try:
            values = yaml.safe_load(path.read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ConfigError("config", str(path), f"a readable YAML file ({exc})") from exc
        if not isinstance(values, dict):
            raise ConfigError("config", str(path), "a YAML mapping of parameter: value")
        dataset = values.pop("dataset", "tumvi")
        return cls.for_dataset(dataset, **values)

    def describe(self) -> str:
        lines = []
        for f in fields(self):
            unit = f" [{f.metadata.get('unit')}]" if f.metadata.get("unit") else ""
            lines.append(f"{f.name:26s} = {getattr(self, f.name)!r:10}{unit}  {f.metadata['doc']}")
        return "\n".join(lines)

    def validate(self) -> None:
        def need(ok: bool, name: str, expected: str) -> None:
            if not ok:
                raise ConfigError(name, getattr(self, name), expected)

        need(self.method in ("ff", "sc", "dongsi"), "method", "ff, sc or dongsi")
        need(self.bias in ("zero", "truth"), "bias", "zero or truth")
        need(self.dataset in DATASET_PROFILES, "dataset", f"one of {sorted(DATASET_PROFILES)}")
        need(self.window_s > 0, "window_s", "a positive window length in seconds")
        need(self.keyframes >= 2, "keyframes", "at least 2 keyframes")
        need(self.K > 0, "K", "a positive number of samples per frame")
        need(self.seed >= 0, "seed", "a non-negative integer")
        need(self.min_samples >= 1, "min_samples", "at least 1")
        need(self.conf_threshold >= 0, "conf_threshold", "a non-negative confidence")
        need(self.ransac_iterations >= 1, "ransac_iterations", "at least 1")
        need(self.ransac_samples_per_frame >= 1, "ransac_samples_per_frame", "at least 1")
        need(self.ransac_threshold > 0, "ransac_threshold", "a positive residual threshold")
        need(self.ransac_select in ("inliers", "residual"), "ransac_select", "inliers or residual")
        need(0 < self.ransac_early_stop <= 1, "ransac_early_stop", "a ratio in (0, 1]")
        need(0 <= self.ransac_min_inlier_ratio <= 1, "ransac_min_inlier_ratio", "a ratio in [0, 1]")
        need(1 <= self.grid_n <= 5, "grid_n", "a grid side from 1 to 5")
        need(self.scale_init in ("linear", "constant"), "scale_init", "linear or constant")
        need(self.scale_init_value > 0, "scale_init_value", "a positive start scale")
        losses = ("cauchy", "huber", "none")
        need(self.robust_loss in losses, "robust_loss", "cauchy, huber or none")
        need(self.sigma_px > 0, "sigma_px", "a positive pixel noise")
        need(self.lm_max_iterations >= 1, "lm_max_iterations", "at least 1")
        need(self.gravity > 0, "gravity", "a positive magnitude")
        # Noise sigmas and factors the solvers divide by: 0 would silently pin a state (or
        # turn every covariance singular) and show up as a misleading nl.* / cov.* failure.
        for name in ("prior_yaw_pos_sigma", "prior_bg_sigma", "prior_ba_sigma", "robust_k"):
            need(getattr(self, name) > 0, name, "a positive value")
        need(
            self.scale_prior_sigma is None or self.scale_prior_sigma > 0,
            "scale_prior_sigma",
            "none or a positive sigma",
        )
        need(self.covariance_inflation > 0, "covariance_inflation", "a positive factor")
        need(self.smoothness_weight >= 0, "smoothness_weight", "a non-negative weight")
        need(self.max_imu_gap_s > 0, "max_imu_gap_s", "a positive gap in seconds")
        need(self.lm_rel_tol >= 0, "lm_rel_tol", "a non-negative tolerance")
        need(self.min_tracks >= 1, "min_tracks", "at least 1")


#: Dataset profiles: the defaults of DESIGN.md §5 that differ between TUM-VI and EuRoC.
DATASET_PROFILES: dict[str, dict[str, Any]] = {
    "tumvi": {
        "min_rotation_deg": 10.0,
        "conf_threshold": 1.1,
        "ransac_threshold": 0.03,
        "max_linear_residual": 0.1,
        "smoothness_weight": 100.0,
        "max_reproj_residual_px": 0.55,
    },
    "euroc": {
        "min_rotation_deg": 5.0,
        "conf_threshold": 1.2,
        "ransac_threshold": 0.01,
        "max_linear_residual": 0.06,
        "smoothness_weight": 30.0,
        "max_reproj_residual_px": 0.6,
    },
}
