"""The Rerun entity tree of the visual debugger: one table of paths, an API kept stable.

The sink (app/rerun_sink.py) logs only these paths, the layouts (layouts/blueprints.py) take
their view origins and contents from them, and docs/app.md's entity table names exactly them
(tested). It lives below both (``layouts`` never imports ``app``), with the evidence plots'
names and pixel box, which the sink draws in and the layouts' views frame. A path
is a template: ``{i}`` is a keyframe index, ``{stage}`` a pipeline stage (timing), ``{method}``
an initialization method, ``{check}`` a check's name (its failure reason), ``{plot}`` an evidence
plot, ``{config}`` a configuration id (overview); the placeholders in ``CHOICES`` take one of a
fixed set of values.
"""

from __future__ import annotations

import re

GRAVITY_SOURCES = ("linear", "refined", "truth")
POSE_SOURCES = ("estimate", "truth")
ERROR_METRICS = ("gravity_deg", "velocity_mps", "scale_pct")
ESTIMATE_STAGES = ("linear", "refined")
COMPARE_METRICS = (*ERROR_METRICS, "total_ms")
EVIDENCE_CATEGORIES = ("obs", "lin", "nl", "cov")
AFFINE_PARAMS = ("scale", "shift")  # the baselines' depth affine z = a d + b
#: The evidence plots of each category (the ``{plot}`` of ``EVIDENCE``, app/evidence.py).
PLOTS: dict[str, tuple[str, ...]] = {
    "obs": ("rotation", "gyro", "accel", "counts"),
    "lin": ("singular_values", "ransac"),
    "nl": ("residual_frames", "residual_regions", "cost"),
    "cov": ("eigenvalues",),
}
#: An evidence plot's pixel box: width, height (its view's visual bounds).
BOX = (360.0, 170.0)

#: Placeholder -> its values; any other placeholder is free (see ``FREE``).
CHOICES: dict[str, tuple[str, ...]] = {
    "gravity": GRAVITY_SOURCES,
    "pose": POSE_SOURCES,
    "metric": ERROR_METRICS,
    "estimate": ESTIMATE_STAGES,
    "compare_metric": COMPARE_METRICS,
    "category": EVIDENCE_CATEGORIES,
    "affine": AFFINE_PARAMS,
}
#: Free placeholder -> the regular expression its values match.
FREE = {
    "i": r"\d+",
    "stage": r"[a-z][a-z0-9_]*",
    "method": r"[a-z][a-z0-9_]*",
    "plot": r"[a-z][a-z0-9_]*",
    "check": r"[a-z]+\.[a-z0-9_]+",
    "config": r"[0-9a-f]{8}",
}

# ---------------------------------------------------------------- 3D scene (frame W)
WORLD = "world"
POINTS_ALL = "world/points/all"
POINTS_SAMPLED = "world/points/sampled"
POINTS_REGIONS = "world/points/regions"
SCALE_GRID = "world/scale_grid"
GRAVITY = "world/gravity/{gravity}"
TRUTH_PATH = "world/truth_path"
COMPARE_GRAVITY = "world/compare/{method}"
# ---------------------------------------------------------------- keyframes (Rerun's SfM layout)
# The camera entity holds the pose (Transform3D) and the static Pinhole; the keyframe image
# and the 2D samples and tracks are its children, so they overlay the image in its 2D view
# and sit on the frustum in 3D.
KEYFRAME = "world/keyframes/{pose}/kf{i}"
IMAGE = "world/keyframes/estimate/kf{i}/image"
SAMPLES_2D = "world/keyframes/estimate/kf{i}/image/samples"
TRACKS = "world/keyframes/estimate/kf{i}/image/tracks"
FRAME_TRACKS = "world/keyframes/estimate/kf{i}/image/frame_tracks"
DEPTH_PRIORS = "world/keyframes/estimate/kf{i}/image/depth_priors"
ALIGNED_TRAJECTORY = "world/aligned_trajectory"
TRACK_PATH = "world/track/{pose}"  # the VIO from the attempt (track toggle) and the truth
# ---------------------------------------------------------------- diagnostics
ATTEMPT = "diagnostics/attempt"
CHECKS = "diagnostics/checks"
MARGIN = "diagnostics/margins/{check}"
EVIDENCE = "diagnostics/evidence/{category}/{plot}"
FAILURE = "diagnostics/failure"
ERROR = "diagnostics/errors/{metric}/{estimate}"
TIMING = "diagnostics/timing_ms/{stage}"
SINGULAR_VALUES = "diagnostics/singular_values"
INLIER_RATIO = "diagnostics/inlier_ratio"
PARAMS = "diagnostics/params"
PARAMS_TEXT = "diagnostics/params_text"
REQUESTS = "diagnostics/requests"
COMPARE_METRIC = "diagnostics/compare/{method}/{compare_metric}"
MARKER = "diagnostics/marker"
POSE_SELECTION = "diagnostics/pose_selection"
DEPTH_AFFINE = "diagnostics/depth_affine/{estimate}/{affine}"
TRACK_ERROR = "diagnostics/track/error_m"  # per tracked frame, on sensor_time
TRACK_OUTCOME = "diagnostics/track/outcome"
# ---------------------------------------------------------------- sequence overview
OVERVIEW_PARAMS = "overview/{config}/params"
OVERVIEW_OUTCOME = "overview/{config}/outcome"
OVERVIEW_GRAVITY = "overview/{config}/gravity_deg"
OVERVIEW_SUCCESS = "overview/{config}/success"

#: The table (docs/app.md, "Entity paths").
ENTITY_PATHS = (
    WORLD,
    POINTS_ALL,
    POINTS_SAMPLED,
    POINTS_REGIONS,
    SCALE_GRID,
    GRAVITY,
    TRUTH_PATH,
    KEYFRAME,
    IMAGE,
    SAMPLES_2D,
    TRACKS,
    FRAME_TRACKS,
    DEPTH_PRIORS,
    COMPARE_GRAVITY,
    ALIGNED_TRAJECTORY,
    TRACK_PATH,
    ATTEMPT,
    CHECKS,
    MARGIN,
    EVIDENCE,
    FAILURE,
    ERROR,
    TIMING,
    SINGULAR_VALUES,
    INLIER_RATIO,
    PARAMS,
    PARAMS_TEXT,
    REQUESTS,
    COMPARE_METRIC,
    MARKER,
    OVERVIEW_PARAMS,
    POSE_SELECTION,
    DEPTH_AFFINE,
    TRACK_ERROR,
    TRACK_OUTCOME,
    OVERVIEW_OUTCOME,
    OVERVIEW_GRAVITY,
    OVERVIEW_SUCCESS,
)
#: Point clouds and images: the bulk of an attempt's bytes (what RecordingBook may drop from
#: old attempts to stay bounded, app/recording.py).
HEAVY = (
    POINTS_ALL, POINTS_SAMPLED, POINTS_REGIONS, IMAGE, SAMPLES_2D, TRACKS, FRAME_TRACKS,
    DEPTH_PRIORS,
)  # fmt: skip

# Groups of the tree that layouts use as view origins and contents (prefixes of table paths).
GRAVITY_ROOT = "world/gravity"
KEYFRAMES_ROOT = "world/keyframes"
ERRORS_ROOT = "diagnostics/errors"
TIMING_ROOT = "diagnostics/timing_ms"
MARGINS_ROOT = "diagnostics/margins"
EVIDENCE_ROOT = "diagnostics/evidence"
DEPTH_AFFINE_ROOT = "diagnostics/depth_affine"
OVERVIEW_ROOT = "overview"
CAMERA_KF = "world/keyframes/estimate/kf{i}"

_PLACEHOLDER = re.compile(r"\{(\w+)\}")


def expand(template: str) -> list[str]:
    """The template with every ``CHOICES`` placeholder replaced by each of its values (free
    placeholders stay): ``world/gravity/{gravity}`` -> the three gravity paths."""
    names = [n for n in _PLACEHOLDER.findall(template) if n in CHOICES]
    if not names:
        return [template]
    name = names[0]
    out = []
    for value in CHOICES[name]:
        out += expand(template.replace("{" + name + "}", value, 1))
    return out


def _regex(template: str) -> re.Pattern:
    parts, pos = [], 0
    for m in _PLACEHOLDER.finditer(template):
        parts.append(re.escape(template[pos : m.start()]))
        name = m.group(1)
        parts.append("(?:" + "|".join(CHOICES[name]) + ")" if name in CHOICES else FREE[name])
        pos = m.end()
    parts.append(re.escape(template[pos:]))
    return re.compile("".join(parts) + r"\Z")


_REGEXES = tuple((t, _regex(t)) for t in ENTITY_PATHS)


def template_of(path: str) -> str | None:
    """The table template a concrete path instantiates (``world/keyframes/estimate/kf3/image``
    -> ``IMAGE``), or None when the path is not in the table."""
    path = path.lstrip("/")
    for template, rx in _REGEXES:
        if rx.match(path):
            return template
    return None


def is_heavy(path: str) -> bool:
    """True for a point cloud or an image path (``HEAVY``)."""
    return template_of(path) in HEAVY
