"""The option table: every parameter of an initialization attempt, in per-stage groups.

One table (OpenVINS ``InertialInitializerOptions`` is the model): each option is a field of a
frozen per-stage group and carries its canonical **name** (the one name users type:
``--name`` on every CLI, ``--set name=value``, YAML keys, sweep names, ``params_json`` in
Rerun), unit, doc, default, valid range or choices, and whether it can be swept. Everything
else (argparse options, ``--describe``, the viser controls, sweeps) is generated from it.

``resolve_config(dataset, config_file, overrides)`` is the one resolver: defaults, then the
dataset profile of the sequence (``DATASET_PROFILES``), then a YAML file, then overrides.
A value out of range is a ``ConfigError`` naming the option and the range, wherever it
came from. Old spellings (``window_s``, ``grid_n``, ``ransac_thr``, ...) are aliases.

Python code reads the groups: ``cfg.window.window_s``, ``cfg.sampling.K``,
``cfg.ransac.iterations``; stages take the whole ``InitConfig`` (KLT takes ``cfg.klt``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import yaml

from ffinit_core.errors import ConfigError

_TRUE = ("true", "1", "yes", "on")
_FALSE = ("false", "0", "no", "off")


@dataclass(frozen=True)
class OptionSpec:
    """One row of the option table (built from the field metadata of the groups)."""

    name: str  # canonical name
    group: str  # InitConfig attribute holding it ("" for the attempt-level options)
    attr: str  # field name in the group's dataclass
    kind: type  # int, float, bool or str
    default: Any
    doc: str
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False  # lo excluded (a positive value)
    choices: tuple[str, ...] | None = None
    optional: bool = False  # None allowed ("none" on the command line)
    sweep: bool = False
    aliases: tuple[str, ...] = ()
    step: float | None = None  # UI step

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")

    def expected(self) -> str:
        """What a valid value looks like, in words (for every error message)."""
        if self.choices is not None:
            text = "one of " + ", ".join(self.choices)
        elif self.kind is str:
            text = "a name"
        elif self.kind is bool:
            text = "true or false"
        else:
            noun = "an integer" if self.kind is int else "a number"
            if self.lo is None and self.hi is None:
                text = noun
            elif self.hi is None:
                text = f"{noun} {'>' if self.lo_open else '>='} {_g(self.lo)}"
            else:
                left = "(" if self.lo_open else "["
                text = f"{noun} in {left}{_g(self.lo)}, {_g(self.hi)}]"
        if self.unit:
            text += f" [{self.unit}]"
        return text + (" or none" if self.optional else "")

    def parse(self, text: str) -> Any:
        """A command-line / --set string to a checked value."""
        s = str(text).strip()
        if self.optional and s.lower() in ("none", "null", ""):
            return None
        if self.kind is bool:
            if s.lower() in _TRUE:
                return True
            if s.lower() in _FALSE:
                return False
            raise ConfigError(self.name, text, self.expected())
        if self.kind is str:
            return self.check(s)
        try:
            number = float(s)
        except ValueError:
            raise ConfigError(self.name, s, self.expected()) from None
        try:
            return self.check(number)
        except ConfigError:
            shown = int(number) if number.is_integer() else number
            raise ConfigError(self.name, shown, self.expected()) from None

    def check(self, value: Any) -> Any:
        """A typed value (YAML, Python, the panel) checked against the table; returns it cast."""
        if value is None:
            if self.optional:
                return None
            raise ConfigError(self.name, value, self.expected())
        if self.kind is bool:
            if isinstance(value, bool):
                return value
            if isinstance(value, str) and value.lower() in _TRUE + _FALSE:
                return value.lower() in _TRUE
            raise ConfigError(self.name, value, self.expected())
        if self.kind is str:
            if not isinstance(value, str) or (self.choices and value not in self.choices):
                raise ConfigError(self.name, value, self.expected())
            return value
        if isinstance(value, bool) or not isinstance(value, int | float):
            try:
                value = float(value)  # numpy scalars, numeric strings from YAML
            except (TypeError, ValueError):
                raise ConfigError(self.name, value, self.expected()) from None
        v = float(value)
        if not math.isfinite(v):
            raise ConfigError(self.name, value, self.expected())
        if self.kind is int:
            if v != int(v):
                raise ConfigError(self.name, value, self.expected())
            v = int(v)
        below = self.lo is not None and (v <= self.lo if self.lo_open else v < self.lo)
        if below or (self.hi is not None and v > self.hi):
            raise ConfigError(self.name, value, self.expected())
        return v


def _g(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e12 else f"{x:g}"


def opt(
    default: Any,
    doc: str,
    unit: str = "",
    *,
    name: str | None = None,
    kind: type | None = None,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    choices: tuple[str, ...] | None = None,
    sweep: bool = False,
    aliases: tuple[str, ...] = (),
    step: float | None = None,
) -> Any:
    """A dataclass field that is a row of the option table."""
    meta = {
        "doc": doc,
        "unit": unit,
        "name": name,
        "kind": kind,
        "lo": lo,
        "hi": hi,
        "lo_open": lo_open,
        "choices": choices,
        "sweep": sweep,
        "aliases": aliases,
        "step": step,
    }
    return field(default=default, metadata=meta)


class _Group:
    """Checks every field against the table when a group is built."""

    GROUP = ""

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            spec = OPTIONS[_NAME_OF[(self.GROUP, f.name)]]
            object.__setattr__(self, f.name, spec.check(getattr(self, f.name)))


@dataclass(frozen=True)
class WindowOptions(_Group):
    """Window and keyframes (DESIGN §5)."""

    GROUP = "window"
    window_s: float = opt(
        0.5, "window length L", "s", name="window", lo=0.1, hi=10.0, sweep=True,
        aliases=("window_s",), step=0.05,
    )  # fmt: skip
    keyframes: int = opt(
        5, "keyframes N spread uniformly over the window, first and last kept", lo=2, hi=30,
        sweep=True, step=1,
    )  # fmt: skip


@dataclass(frozen=True)
class SamplingOptions(_Group):
    """Sampling of the point maps (DESIGN §5)."""

    GROUP = "sampling"
    conf_threshold: float = opt(
        1.1, "drop point-map cells with confidence below this", lo=0.0, hi=100.0, sweep=True,
        step=0.05,
    )  # fmt: skip
    K: int = opt(
        100, "samples per frame (one per patch)", lo=1, hi=2000, sweep=True, aliases=("k",),
        step=10,
    )  # fmt: skip


@dataclass(frozen=True)
class LinearOptions(_Group):
    """The feature-free linear system and its solve."""

    GROUP = "linear"
    rank_rtol: float = opt(
        1e-9, "singular value / largest below this counts as rank loss", lo=0.0, hi=1e-3,
        lo_open=True,
    )  # fmt: skip


@dataclass(frozen=True)
class RansacOptions(_Group):
    """RANSAC over the linear system (DESIGN §5)."""

    GROUP = "ransac"
    enabled: bool = opt(True, "run RANSAC before the final solve", name="ransac", sweep=True)
    iterations: int = opt(
        200, "RANSAC hypotheses", name="ransac_iterations", lo=1, hi=5000, sweep=True, step=10
    )
    samples_per_frame: int = opt(
        10, "samples of every frame in one hypothesis", name="ransac_samples", lo=1, hi=100,
        sweep=True, aliases=("ransac_samples_per_frame",), step=1,
    )  # fmt: skip
    threshold: float = opt(
        0.03, "inlier if the unweighted 2-row residual norm is below this",
        name="ransac_threshold", lo=0.0, hi=1.0, lo_open=True, sweep=True,
        aliases=("ransac_thr",), step=0.001,
    )  # fmt: skip
    select: str = opt(
        "inliers", "inliers (most inliers) or residual (paper Alg. 1)", name="ransac_select",
        choices=("inliers", "residual"), sweep=True,
    )  # fmt: skip
    early_stop: float = opt(
        0.95, "stop early above this inlier ratio", name="ransac_early_stop", lo=0.0, hi=1.0,
        lo_open=True,
    )  # fmt: skip


@dataclass(frozen=True)
class RefineOptions(_Group):
    """FF / SC / feature VI-BA (DESIGN §5) and the covariance."""

    GROUP = "refine"
    grid_n: int = opt(
        3, "regional scale grid n x n", name="grid", lo=1, hi=5, sweep=True,
        aliases=("grid_n",), step=1,
    )  # fmt: skip
    smoothness_weight: float = opt(
        100.0, "weight of s_j - s_l between 4-neighbour regions", name="smoothness", lo=0.0,
        hi=1e6, sweep=True, aliases=("smoothness_weight",),
    )  # fmt: skip
    scale_prior_sigma: float | None = opt(
        None, "optional prior on every scale around its start", kind=float, lo=0.0,
        lo_open=True,
    )  # fmt: skip
    scale_init: str = opt(
        "linear", "linear (start from the linear scale) or constant",
        choices=("linear", "constant"), sweep=True,
    )  # fmt: skip
    scale_init_value: float = opt(
        1.0, "start value when scale_init = constant", lo=0.0, hi=1e3, lo_open=True
    )
    robust_loss: str = opt(
        "cauchy", "cauchy, huber or none (per row, Scalar reweighting)",
        choices=("cauchy", "huber", "none"), sweep=True,
    )  # fmt: skip
    robust_k: float = opt(1.0, "robust loss parameter", "px", lo=0.0, hi=100.0, lo_open=True)
    sigma_px: float = opt(
        1.0, "reprojection noise on the model grid", "px", lo=0.0, hi=100.0, lo_open=True
    )
    prior_yaw_pos_sigma: float = opt(
        1e-5, "prior on keyframe 0 yaw (rad) and position (m)", lo=0.0, hi=10.0, lo_open=True
    )
    prior_bg_sigma: float = opt(0.05, "prior on b_g", "rad/s", lo=0.0, hi=10.0, lo_open=True)
    prior_ba_sigma: float = opt(0.1, "prior on b_a", "m/s^2", lo=0.0, hi=100.0, lo_open=True)
    lm_max_iterations: int = opt(
        100, "Levenberg-Marquardt iterations (more: nl.not_converged)", lo=1, hi=1000,
        sweep=True,
    )  # fmt: skip
    lm_rel_tol: float = opt(1e-5, "convergence: relative cost decrease", lo=0.0, hi=1.0)
    covariance_inflation: float = opt(
        1.0, "factor on the covariance (OpenVINS-style, 1 = none)", lo=0.0, hi=1e6,
        lo_open=True,
    )  # fmt: skip


@dataclass(frozen=True)
class KltOptions(_Group):
    """KLT feature tracks over the keyframes (SC)."""

    GROUP = "klt"
    max_features: int = opt(
        200, "features detected in the first keyframe", name="klt_max_features", lo=1,
        hi=5000, sweep=True,
    )  # fmt: skip
    min_track_length: int = opt(
        3, "keyframes a track must reach", name="klt_min_track_length", lo=2, hi=30
    )
    fb_threshold_px: float = opt(
        1.0, "forward-backward check", "px", name="klt_fb_threshold", lo=0.0, hi=100.0,
        lo_open=True, aliases=("klt_fb_threshold_px",),
    )  # fmt: skip


@dataclass(frozen=True)
class AcceptanceOptions(_Group):
    """The thresholds of the acceptance checks, in pipeline order (failure reason each)."""

    GROUP = "accept"
    max_imu_gap_s: float = opt(
        0.05, "obs.imu_gap: largest gap between IMU samples inside the window", "s",
        name="max_imu_gap", lo=0.0, hi=10.0, lo_open=True, aliases=("max_imu_gap_s",),
    )  # fmt: skip
    min_rotation_deg: float = opt(
        10.0, "obs.low_rotation: integrated gyro rotation over the window", "deg",
        name="min_rotation", lo=0.0, hi=360.0, sweep=True, aliases=("min_rotation_deg",),
        step=0.5,
    )  # fmt: skip
    min_samples: int = opt(
        50, "obs.too_few_samples: fewest samples over all frames", lo=1, hi=100000
    )
    max_cond_block: float = opt(
        1e8, "lin.ill_conditioned: largest condition number of the [s, v] block", lo=1.0
    )
    ransac_min_inlier_ratio: float = opt(
        0.5, "lin.ransac_inliers: fewest RANSAC inliers (ratio)", name="ransac_min_inliers",
        lo=0.0, hi=1.0, aliases=("ransac_min_inlier_ratio",),
    )  # fmt: skip
    max_linear_residual: float = opt(
        0.1, "lin.residual: mean weighted residual over the RANSAC inlier rows", lo=0.0,
        lo_open=True, sweep=True,
    )  # fmt: skip
    gravity_norm_tol: float = opt(
        1e-3, "lin.gravity_norm: | |g| - 9.81 |", "m/s^2", lo=0.0, hi=10.0, lo_open=True
    )
    max_reproj_residual_px: float = opt(
        0.55, "nl.residual: mean reprojection residual after refinement", "px",
        name="max_reproj_residual", lo=0.0, hi=100.0, lo_open=True, sweep=True,
        aliases=("max_reproj_residual_px",),
    )  # fmt: skip
    max_scale_std: float = opt(
        0.5, "nl.scale_spread: std of the regional scales", lo=0.0, lo_open=True
    )
    min_tracks: int = opt(15, "obs.too_few_tracks: fewest tracks (sc)", lo=1, hi=10000)


# ---------------------------------------------------------------------- issue 13: baselines
# The continuous feature tracker and the baselines' own thresholds (OpenVINS ov_init values
# where it has them; docs/baselines.md). Kept in one block so other groups merge beside it.
@dataclass(frozen=True)
class TrackerOptions(_Group):
    """The continuous KLT feature tracker over every camera frame (features/tracker.py)."""

    GROUP = "tracker"
    max_features: int = opt(
        50, "features kept alive; re-detected when lost (OpenVINS init_max_features)",
        name="tracker_features", lo=10, hi=2000, sweep=True, step=10,
    )  # fmt: skip
    fast_threshold: int = opt(
        20, "FAST corner threshold (grey levels)", name="tracker_fast_threshold", lo=1, hi=255
    )
    grid: int = opt(
        5, "detection grid n x n: new corners go to cells with too few features",
        name="tracker_grid", lo=1, hi=20,
    )  # fmt: skip
    min_distance_px: float = opt(
        10.0, "minimum spacing between features", "px", name="tracker_min_distance",
        lo=1.0, hi=100.0, aliases=("tracker_min_px_dist",),
    )  # fmt: skip
    lk_window_px: int = opt(
        15, "Lucas-Kanade window side", "px", name="tracker_lk_window", lo=5, hi=51
    )
    lk_levels: int = opt(5, "Lucas-Kanade pyramid levels", name="tracker_lk_levels", lo=0, hi=8)
    fb_threshold_px: float = opt(
        1.0, "forward-backward check: tracking back must land this close (0: off)", "px",
        name="tracker_fb_threshold", lo=0.0, hi=100.0,
    )  # fmt: skip
    ransac: bool = opt(
        True, "fundamental-matrix RANSAC between consecutive frames (OpenVINS)",
        name="tracker_ransac",
    )  # fmt: skip
    equalize: bool = opt(
        True, "histogram-equalise every frame before tracking (OpenVINS HISTOGRAM)",
        name="tracker_equalize",
    )  # fmt: skip
    images: str = opt(
        "raw", "track on the raw camera frames (OpenVINS) or on the model grid",
        name="tracker_images", choices=("raw", "grid"),
    )  # fmt: skip


@dataclass(frozen=True)
class BaselineOptions(_Group):
    """The baselines' own checks and weights (dongsi, lc, dep_ab, dep_const)."""

    GROUP = "baselines"
    min_features: int = opt(
        8, "obs.too_few_tracks: fewest features a feature-based baseline uses (OpenVINS: 8)",
        name="baseline_min_features", lo=1, hi=10000,
    )  # fmt: skip
    dongsi_poses: int = opt(
        6, "obs.too_few_poses: fewest pose times Dong-Si selects (OpenVINS init_dyn_num_pose)",
        lo=3, hi=30,
    )  # fmt: skip
    dongsi_min_rotation_deg: float = opt(
        10.0, "obs.low_rotation: gyro rotation over Dong-Si's poses (OpenVINS init_dyn_min_deg)",
        "deg", name="dongsi_min_rotation", lo=0.0, hi=360.0, sweep=True,
    )  # fmt: skip
    dongsi_min_db_ratio: float = opt(
        0.75, "obs.too_few_tracks: features in the window's tracks, as a fraction of "
        "tracker_features (OpenVINS: 0.75)", lo=0.0, hi=10.0,
    )  # fmt: skip
    dongsi_residual_gate: bool = opt(
        False, "nl.residual for Dong-Si: refuse a VI-BA whose mean reprojection residual "
        "exceeds max_reproj_residual (OpenVINS has no such gate: off)",
    )  # fmt: skip
    dongsi_max_iterations: int = opt(
        50, "nl.not_converged for Dong-Si: its VI-BA's iteration cap (OpenVINS "
        "init_dyn_mle_max_iter)", lo=1, hi=1000, sweep=True,
    )  # fmt: skip
    depth_sigma: float = opt(
        0.05, "depth factors of dep_ab / dep_const: sigma of log depth (0.05 = 5 %)",
        lo=0.0, hi=10.0, lo_open=True,
    )  # fmt: skip
    lc_gravity_tol: float = opt(
        1.0, "lin.alignment: | |g| - 9.81 | of LC's free alignment (VINS-Mono: 1)", "m/s^2",
        lo=0.0, hi=100.0, lo_open=True,
    )  # fmt: skip


# ---------------------------------------------------------------------- end of issue 13 block


# ---------------------------------------------------------------------- issue 12: tracking
# The VIO that starts from an initializer's result (ffinit_core/track/, docs/tracking.md).
# Defaults measured on room1 (docs/tracking.md); kept in one block so other groups merge
# beside it. Its KLT reads the tracker group's Lucas-Kanade / FAST / RANSAC settings and
# overrides the feature count and spacing with track_features / track_min_distance.
@dataclass(frozen=True)
class TrackOptions(_Group):
    """The VIO tracking after an initialization and the paper's success criterion."""

    GROUP = "track"
    window_s: float = opt(
        10.0, "tracked window from the init window's start (ffinit-run / ffinit-viz; the "
        "evaluation tracks to its segment's end)", "s", name="track_window", lo=0.5, hi=600.0,
    )  # fmt: skip
    ate_bound_m: float = opt(
        0.5, "track.ate: the paper's success needs Traj. ATE below this", "m",
        name="track_ate_bound", lo=0.0, hi=100.0, lo_open=True, sweep=True,
    )  # fmt: skip
    keyframe_every: int = opt(
        2, "every k-th camera frame is a smoother keyframe (20 Hz camera: 10 Hz)",
        name="track_keyframe_every", lo=1, hi=20,
    )  # fmt: skip
    lag_s: float = opt(1.5, "fixed-lag smoother window", "s", name="track_lag", lo=0.1, hi=30.0)
    max_features: int = opt(
        150, "KLT features kept alive, replenished every frame", name="track_features",
        lo=10, hi=2000,
    )  # fmt: skip
    min_distance_px: float = opt(
        20.0, "minimum spacing between the KLT features (model grid)", "px",
        name="track_min_distance", lo=1.0, hi=100.0,
    )  # fmt: skip
    sigma_px: float = opt(
        1.0, "reprojection noise on the model grid", "px", name="track_sigma", lo=0.0,
        hi=100.0, lo_open=True,
    )  # fmt: skip
    robust_loss: str = opt(
        "cauchy", "robust kernel of the reprojection factors (cauchy, huber or none)",
        name="track_robust_loss", choices=("cauchy", "huber", "none"),
    )  # fmt: skip
    robust_k: float = opt(
        1.345, "robust kernel parameter, in sigmas", name="track_robust_k", lo=0.0, hi=100.0,
        lo_open=True,
    )  # fmt: skip
    min_observations: int = opt(
        3, "keyframe observations before a track becomes a landmark", name="track_min_obs",
        lo=2, hi=50,
    )  # fmt: skip
    min_parallax_deg: float = opt(
        2.0, "largest ray angle a new landmark needs", "deg", name="track_min_parallax",
        lo=0.0, hi=90.0,
    )  # fmt: skip
    max_reproj_px: float = opt(
        2.0, "a new landmark's largest reprojection error", "px", name="track_max_reproj",
        lo=0.0, hi=100.0, lo_open=True,
    )  # fmt: skip
    gate_px: float = opt(
        10.0, "an observation this far from its landmark's predicted projection ends the "
        "association", "px", name="track_gate", lo=0.0, hi=1000.0, lo_open=True,
    )  # fmt: skip
    min_depth_m: float = opt(
        0.1, "nearest landmark depth", "m", name="track_min_depth", lo=0.0, hi=100.0,
        lo_open=True,
    )  # fmt: skip
    max_depth_m: float = opt(
        40.0, "farthest landmark depth", "m", name="track_max_depth", lo=0.0, hi=1e4,
        lo_open=True,
    )  # fmt: skip
    extra_iterations: int = opt(
        1, "extra iSAM2 iterations per keyframe", name="track_extra_iterations", lo=0, hi=10
    )
    relinearize_threshold: float = opt(
        0.01, "iSAM2 relinearization threshold", name="track_relinearize", lo=0.0, hi=10.0,
        lo_open=True,
    )  # fmt: skip
    prior_inflation: float = opt(
        1.0, "factor on the initializer's covariance used as the prior (1: trust it, as "
        "OpenVINS)", name="track_prior_inflation", lo=0.0, hi=1e6, lo_open=True,
    )  # fmt: skip
    lost_min_tracks: int = opt(
        15, "track.lost: fewer KLT tracks than this for track_lost_frames frames in a row",
        name="track_lost_tracks", lo=0, hi=10000,
    )  # fmt: skip
    lost_frames: int = opt(
        5, "track.lost: consecutive frames with too few tracks", name="track_lost_frames",
        lo=1, hi=1000,
    )  # fmt: skip
    max_speed_mps: float = opt(
        5.0, "track.diverged: speed above this", "m/s", name="track_max_speed", lo=0.0,
        lo_open=True,
    )  # fmt: skip
    max_bg_radps: float = opt(
        0.5, "track.diverged: |b_g| above this", "rad/s", name="track_max_bg", lo=0.0,
        lo_open=True,
    )  # fmt: skip
    max_ba_mps2: float = opt(
        2.0, "track.diverged: |b_a| above this", "m/s^2", name="track_max_ba", lo=0.0,
        lo_open=True,
    )  # fmt: skip


# ---------------------------------------------------------------------- end of issue 12 block


#: InitConfig attribute -> group class, in pipeline order.
GROUPS: dict[str, type] = {
    "window": WindowOptions,
    "sampling": SamplingOptions,
    "linear": LinearOptions,
    "ransac": RansacOptions,
    "refine": RefineOptions,
    "klt": KltOptions,
    "accept": AcceptanceOptions,
    "tracker": TrackerOptions,  # issue 13
    "baselines": BaselineOptions,  # issue 13
    "track": TrackOptions,  # issue 12
}

#: Dataset profiles: the defaults of DESIGN.md §5 that differ between TUM-VI and EuRoC.
DATASET_PROFILES: dict[str, dict[str, Any]] = {
    "tumvi": {
        "min_rotation": 10.0,
        "conf_threshold": 1.1,
        "ransac_threshold": 0.03,
        "max_linear_residual": 0.1,
        "smoothness": 100.0,
        "max_reproj_residual": 0.55,
    },
    "euroc": {
        "min_rotation": 5.0,
        "conf_threshold": 1.2,
        "ransac_threshold": 0.01,
        "max_linear_residual": 0.06,
        "smoothness": 30.0,
        "max_reproj_residual": 0.6,
    },
}
#: The profile of sequences from other rigs (their thresholds are TUM-VI's until measured).
DEFAULT_DATASET = "tumvi"


@dataclass(frozen=True)
class InitConfig(_Group):
    """All parameters of one attempt: the attempt-level options and the stage groups.

    Build it with ``resolve_config`` / ``InitConfig.for_dataset``; ``replace(name=value)``
    and ``to_dict()`` use the canonical (flat) names of the table.
    """

    GROUP = ""
    method: str = opt("ff", "initialization method (see the method registry: ff, sc, dongsi, ...)")
    model: str = opt("vggt", "point-map model: emulator profile (perfect, vggt, pi3) or real model")
    seed: int = opt(0, "seed of RANSAC and of the emulator's model errors", lo=0, hi=2**31 - 1)
    bias: str = opt(
        "zero", "IMU bias linearization point: zero (paper) or truth (diagnosis)",
        choices=("zero", "truth"),
    )  # fmt: skip
    dataset: str = opt(
        DEFAULT_DATASET, "dataset profile the thresholds come from",
        choices=tuple(DATASET_PROFILES),
    )  # fmt: skip
    gravity: float = opt(9.81, "gravity magnitude", "m/s^2", lo=0.0, hi=20.0, lo_open=True)
    window: WindowOptions = field(default_factory=WindowOptions)
    sampling: SamplingOptions = field(default_factory=SamplingOptions)
    linear: LinearOptions = field(default_factory=LinearOptions)
    ransac: RansacOptions = field(default_factory=RansacOptions)
    refine: RefineOptions = field(default_factory=RefineOptions)
    klt: KltOptions = field(default_factory=KltOptions)
    accept: AcceptanceOptions = field(default_factory=AcceptanceOptions)
    tracker: TrackerOptions = field(default_factory=TrackerOptions)  # issue 13
    baselines: BaselineOptions = field(default_factory=BaselineOptions)  # issue 13
    track: TrackOptions = field(default_factory=TrackOptions)  # issue 12

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name not in GROUPS:
                spec = OPTIONS[_NAME_OF[("", f.name)]]
                object.__setattr__(self, f.name, spec.check(getattr(self, f.name)))
        if not self.method.isidentifier():
            raise ConfigError("method", self.method, "a method name (ff, sc, dongsi, ...)")

    # ------------------------------------------------------------------ flat view
    def get(self, name: str) -> Any:
        """The value of the option ``name`` (canonical name or alias)."""
        spec = OPTIONS[canonical_name(name)]
        holder = getattr(self, spec.group) if spec.group else self
        return getattr(holder, spec.attr)

    def to_dict(self) -> dict[str, Any]:
        """{canonical name: value} in table order (what YAML, params_json and rows use)."""
        return {name: self.get(name) for name in OPTIONS}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> InitConfig:
        """A config from flat names (canonical or alias); unknown names are a ConfigError."""
        per_group: dict[str, dict[str, Any]] = {g: {} for g in GROUPS}
        top: dict[str, Any] = {}
        for key, value in values.items():
            spec = OPTIONS[canonical_name(key)]
            (per_group[spec.group] if spec.group else top)[spec.attr] = value
        groups = {g: GROUPS[g](**kw) for g, kw in per_group.items()}
        return cls(**top, **groups)

    def replace(self, **changes: Any) -> InitConfig:
        """A copy with options changed by flat name, checked."""
        if not changes:
            return self
        merged = self.to_dict()
        for key, value in changes.items():
            merged[canonical_name(key)] = value
        return InitConfig.from_dict(merged)

    @classmethod
    def for_dataset(cls, dataset: str, **overrides: Any) -> InitConfig:
        """Defaults of a dataset profile with overrides applied and checked."""
        return resolve_config(dataset, None, overrides)

    def to_yaml(self) -> str:
        """The options as YAML (flat canonical names): a file ``--config`` reads back."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    @classmethod
    def from_yaml(cls, path: Path | str) -> InitConfig:
        values = read_config_file(path)
        return resolve_config(values.pop("dataset", None), None, values)

    def describe(self) -> str:
        return describe(self)


# ---------------------------------------------------------------------- the table itself
def _build_table() -> tuple[dict[str, OptionSpec], dict[tuple[str, str], str]]:
    table: dict[str, OptionSpec] = {}
    name_of: dict[tuple[str, str], str] = {}
    sources = [("", InitConfig)] + list(GROUPS.items())
    for group, cls in sources:
        for f in fields(cls):
            if group == "" and f.name in GROUPS:
                continue
            m = f.metadata
            name = m.get("name") or f.name
            kind = m.get("kind") or type(f.default)
            spec = OptionSpec(
                name=name,
                group=group,
                attr=f.name,
                kind=kind,
                default=f.default,
                doc=m["doc"],
                unit=m.get("unit", ""),
                lo=m.get("lo"),
                hi=m.get("hi"),
                lo_open=m.get("lo_open", False),
                choices=m.get("choices"),
                optional=f.default is None,
                sweep=m.get("sweep", False),
                aliases=tuple(m.get("aliases", ())),
                step=m.get("step"),
            )
            if name in table:
                raise RuntimeError(f"option {name} is defined twice")  # a programming error
            table[name] = spec
            name_of[(group, f.name)] = name
    return table, name_of


OPTIONS, _NAME_OF = _build_table()
#: alias (and hyphenated spelling) -> canonical name
ALIASES: dict[str, str] = {}
for _spec in OPTIONS.values():
    for _a in (_spec.name.replace("_", "-"), *_spec.aliases):
        ALIASES[_a] = _spec.name
        ALIASES[_a.replace("_", "-")] = _spec.name


def canonical_name(name: str) -> str:
    """The canonical name of an option (given its name, alias or hyphenated spelling)."""
    key = str(name).strip()
    if key in OPTIONS:
        return key
    if key in ALIASES:
        return ALIASES[key]
    raise ConfigError(key, "?", "a known option (see --describe)")


def sweepable() -> list[str]:
    return [n for n, s in OPTIONS.items() if s.sweep]


def parse_assignment(text: str) -> tuple[str, Any]:
    """``NAME=VALUE`` (``--set``) -> (canonical name, checked value)."""
    name, sep, value = str(text).partition("=")
    if not sep or not name.strip():
        raise ConfigError("set", text, "NAME=VALUE (see --describe for the names)")
    key = canonical_name(name)
    return key, OPTIONS[key].parse(value)


def read_config_file(path: Path | str) -> dict[str, Any]:
    """A YAML file of ``name: value`` (canonical names or aliases), each value checked."""
    path = Path(path)
    try:
        values = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError("config", str(path), f"a readable YAML file ({exc})") from exc
    if values is None:
        return {}
    if not isinstance(values, dict):
        raise ConfigError("config", str(path), "a YAML mapping of option: value")
    out = {}
    for key, value in values.items():
        try:
            name = canonical_name(str(key))
            out[name] = OPTIONS[name].check(value)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc.name}", exc.value, exc.expected) from None
    return out


def resolve_config(
    dataset: str | None = None,
    config_file: Path | str | dict | None = None,
    overrides: dict[str, Any] | None = None,
) -> InitConfig:
    """The one resolver: defaults < dataset profile < config file < overrides.

    ``dataset``: the sequence's dataset (a name without a profile uses DEFAULT_DATASET);
    a ``dataset`` option in the file or the overrides wins. ``config_file``: a YAML path or an
    already-read mapping. Every value is checked against the table.
    """
    file_values = (
        dict(config_file) if isinstance(config_file, dict) else
        read_config_file(config_file) if config_file is not None else {}
    )  # fmt: skip
    over = {canonical_name(k): v for k, v in (overrides or {}).items()}
    chosen = over.get("dataset", file_values.get("dataset", dataset))
    if chosen is None or chosen not in DATASET_PROFILES:
        if "dataset" in over or "dataset" in file_values:
            OPTIONS["dataset"].check(chosen)  # a bad explicit choice is an error
        chosen = DEFAULT_DATASET
    values = {**DATASET_PROFILES[chosen], **file_values, **over, "dataset": chosen}
    return InitConfig.from_dict(values)


def describe(config: InitConfig | None = None) -> str:
    """Every option with its value, unit, range, sweepability and meaning, grouped."""
    config = config or InitConfig()
    lines = []
    titles = {"": "attempt", **{g: g for g in GROUPS}}
    for group, title in titles.items():
        doc = (GROUPS[group].__doc__ or "").strip().split("\n")[0] if group else "the attempt"
        lines.append(f"[{title}] {doc}")
        for spec in OPTIONS.values():
            if spec.group != group:
                continue
            value = config.get(spec.name)
            sweep = "sweep" if spec.sweep else ""
            lines.append(
                f"  {spec.flag:24s} {value!r:10} {spec.expected():34s} {sweep:5s} {spec.doc}"
            )
    return "\n".join(lines)


def option_groups() -> dict[str, list[OptionSpec]]:
    """Specs per group (attempt-level options under "")."""
    out: dict[str, list[OptionSpec]] = {"": [], **{g: [] for g in GROUPS}}
    for spec in OPTIONS.values():
        out[spec.group].append(spec)
    return out


__all__ = [
    "ALIASES",
    "DATASET_PROFILES",
    "DEFAULT_DATASET",
    "GROUPS",
    "OPTIONS",
    "AcceptanceOptions",
    "BaselineOptions",
    "InitConfig",
    "KltOptions",
    "LinearOptions",
    "OptionSpec",
    "RansacOptions",
    "RefineOptions",
    "SamplingOptions",
    "TrackOptions",
    "TrackerOptions",
    "WindowOptions",
    "canonical_name",
    "describe",
    "parse_assignment",
    "read_config_file",
    "resolve_config",
    "sweepable",
]
