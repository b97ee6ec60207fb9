"""The geometry of one attempt, computed once and drawn by both views (Rerun and viser).

Everything 3D is expressed in the display frame W = the estimate's gravity-aligned G with
its origin at I0 (refined estimate if any, else linear, else the truth's gravity), so
estimate and truth are compared as seen from I0 (the yaw of G is free). The truth is shown
as seen from I0: its I0 orientation is mapped onto the estimate's, so the two differ only by
what was estimated wrong. Gravity arrows show the physical direction -g_I0/|g| (1 m) in W.

The colours are here too: both views draw the same scene with the same colours.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ffinit_core.init.linear import gravity_aligned_rotation
from ffinit_core.init.records import InitResult, RansacResult, Regions, Samples, Truth

GREEN, RED, BLUE, GREY = (40, 200, 60), (230, 40, 40), (40, 110, 240), (150, 150, 150)
GRAVITY_COLORS = {"linear": (255, 160, 0), "refined": BLUE, "truth": GREEN}
METHOD_COLORS = {
    "ff": BLUE, "sc": (200, 60, 200), "dongsi": (255, 160, 0), "lc": (0, 190, 190),
    "dep_ab": (150, 100, 40), "dep_const": (120, 120, 0),
}  # fmt: skip
ALIGNED_COLOR = (0, 190, 190)
GRAVITY_ARROW_M = 1.0


def palette(n: int) -> np.ndarray:
    """n distinct RGB colours (uint8 [n,3]) from an HSV wheel; region and frame colours."""
    return np.array(
        [[int(255 * c) for c in colorsys.hsv_to_rgb(k / max(n, 1), 0.75, 0.95)] for k in range(n)],
        dtype=np.uint8,
    ).reshape(n, 3)


@dataclass
class AttemptScene:
    """The geometry of one attempt in the display frame W (see the module docstring).

    sampled [M,3] with inlier [M], sample_pixel [M,2] (model-grid pixels) and sample_frame
    [M]; region_index [inliers] into n_regions colours; points_all [P,3] with
    points_all_frame [P] and points_all_pixel [P,2] (row, col on the model grid, multiples of
    ``stride``); grid_strips [n*n] closed 5-point outlines with grid_labels; gravity
    {linear, refined, truth}: -g/|g| in W (1 m) or None; cameras {estimate, truth}:
    (R_W_C [N,3,3], p_W_C [N,3]); compare {method: -g/|g| in W or None} in compare mode;
    image_hw: the keyframe images' size when the window carried them; truth_path [P,3]: the
    true IMU positions over the window in W (placed like the truth cameras); aligned [N,3]:
    LC's aligned camera trajectory (the model's camera centres times its scale) in W.
    """

    R_W_I0: np.ndarray
    scale: float
    n_keyframes: int = 0
    stride: int = 1
    sampled: np.ndarray | None = None
    inlier: np.ndarray | None = None
    sample_pixel: np.ndarray | None = None
    sample_frame: np.ndarray | None = None
    region_index: np.ndarray | None = None
    n_regions: int = 0
    points_all: np.ndarray | None = None
    points_all_frame: np.ndarray | None = None
    points_all_pixel: np.ndarray | None = None
    grid_strips: list[np.ndarray] | None = None
    grid_labels: list[str] | None = None
    gravity: dict[str, np.ndarray | None] = field(default_factory=dict)
    cameras: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    compare: dict[str, np.ndarray | None] | None = None
    image_hw: tuple[int, int] | None = None
    truth_path: np.ndarray | None = None
    aligned: np.ndarray | None = None

    def points_all_every(self, stride: int) -> tuple[np.ndarray, np.ndarray]:
        """(points [P',3], frame [P']) at about every ``stride``-th pixel: every k-th point of
        the scene's own stride with k = round(stride / self.stride) >= 1 (exactly every
        stride-th pixel when stride is a multiple of the scene's)."""
        if self.points_all is None:
            return np.zeros((0, 3)), np.zeros(0, int)
        step = self.stride * max(1, int(round(stride / self.stride)))
        keep = np.all(self.points_all_pixel % step == 0, axis=1)
        return self.points_all[keep], self.points_all_frame[keep]


def display_frame(result: InitResult) -> tuple[np.ndarray, float]:
    """R_W_I0 and the scale that makes predicted points metric: refined, else linear, else
    the truth (gravity-aligned by Gram-Schmidt), else identity and 1."""
    est = result.refined or result.linear
    truth = result.truth
    if est is not None and est.R_G_Ii is not None:
        R = np.asarray(est.R_G_Ii[0], float)
    elif truth is not None:
        R = gravity_aligned_rotation(np.asarray(truth.g_I0, float))
    else:
        R = np.eye(3)
    if result.refined is not None:
        s = result.refined.scale
    elif result.linear is not None:
        s = result.linear.scale
    elif truth is not None and truth.scale is not None:
        s = truth.scale
    else:
        s = 1.0
    return R, float(s)


def to_world(points_C0, R_W_I0, scale, R_I_C, p_I_C) -> np.ndarray:
    """p_W = R_W_I0 (s R_I_C p̄ + p_I_C): predicted C0 points, metric, in W."""
    p_I0 = scale * np.asarray(points_C0, float) @ np.asarray(R_I_C).T + np.asarray(p_I_C)
    return p_I0 @ R_W_I0.T


def down_arrow(g_I0, R_W_I0) -> np.ndarray | None:
    """-g/|g| (GRAVITY_ARROW_M long) in W, or None when g was not estimated."""
    if g_I0 is None:
        return None
    return -GRAVITY_ARROW_M * R_W_I0 @ np.asarray(g_I0, float) / np.linalg.norm(g_I0)


def attempt_scene(
    result: InitResult, records: dict[str, Any], R_I_C, p_I_C, stride: int = 8
) -> AttemptScene:
    """Everything 3D of an attempt from its result and stage records (window, samples,
    ransac, regions, prediction); the point maps every ``stride``-th pixel."""
    R_W_I0, scale = display_frame(result)
    window = result.window or records.get("window")
    k = max(1, int(stride))
    scene = AttemptScene(R_W_I0, scale, len(window.t_ns) if window is not None else 0, k)
    if window is not None and window.images is not None:
        scene.image_hw = tuple(int(v) for v in np.asarray(window.images).shape[1:3])
    samples: Samples | None = records.get("samples")
    ransac: RansacResult | None = records.get("ransac")
    regions: Regions | None = records.get("regions")
    if samples is not None:
        scene.sampled = to_world(samples.points_C0, R_W_I0, scale, R_I_C, p_I_C)
        scene.sample_pixel = np.asarray(samples.pixel)
        scene.sample_frame = np.asarray(samples.frame)
        scene.inlier = (
            np.asarray(ransac.inlier_mask, bool)
            if ransac is not None
            else np.ones(len(samples), bool)
        )
        if regions is not None and len(regions.index) == int(scene.inlier.sum()):
            scene.region_index = np.asarray(regions.index, int)
            scene.n_regions = int(regions.n) ** 2
    prediction = records.get("prediction")
    if prediction is not None:
        pts = np.asarray(prediction.points_C0)[:, ::k, ::k]
        conf = np.asarray(prediction.conf)[:, ::k, ::k]
        n, h, w = conf.shape
        frame, row, col = np.meshgrid(
            np.arange(n), k * np.arange(h), k * np.arange(w), indexing="ij"
        )
        valid = (conf > 0) & np.all(np.isfinite(pts), axis=-1)
        scene.points_all = to_world(pts[valid], R_W_I0, scale, R_I_C, p_I_C)
        scene.points_all_frame = frame[valid]
        scene.points_all_pixel = np.stack([row[valid], col[valid]], axis=1)
        scene.n_keyframes = max(scene.n_keyframes, n)
    if regions is not None:
        scene.grid_strips, scene.grid_labels = scale_grid(
            regions, result, R_W_I0, scale, R_I_C, p_I_C
        )
    scene.gravity = {
        "linear": down_arrow(result.linear.g_I0 if result.linear is not None else None, R_W_I0),
        "refined": down_arrow(result.refined.g_I0 if result.refined is not None else None, R_W_I0),
        "truth": down_arrow(result.truth.g_I0 if result.truth is not None else None, R_W_I0),
    }
    R_I_C, p_I_C = np.asarray(R_I_C, float), np.asarray(p_I_C, float)

    def cams(R_W_Ii: np.ndarray, p_W_Ii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return R_W_Ii @ R_I_C, R_W_Ii @ p_I_C + p_W_Ii

    est = result.refined or result.linear
    if est is not None:
        scene.cameras["estimate"] = cams(np.asarray(est.R_G_Ii), np.asarray(est.p_G_Ii))
    aligned = records.get("aligned_trajectory")
    if aligned is not None and result.linear is not None:
        # LC's linear G and W share the origin I0; W may be the refined G (another yaw)
        R_W_G = R_W_I0 @ np.asarray(result.linear.R_G_Ii[0], float).T
        scene.aligned = np.asarray(aligned.p_G_Ci, float) @ R_W_G.T
    truth: Truth | None = result.truth
    if truth is not None and truth.R_G_Ii is not None:
        R_W_G = (
            R_W_I0 @ np.asarray(truth.R_G_Ii[0]).T
        )  # truth seen from I0, placed like the estimate
        R = np.einsum("ab,nbc->nac", R_W_G, np.asarray(truth.R_G_Ii))
        scene.cameras["truth"] = cams(R, np.asarray(truth.p_G_Ii) @ R_W_G.T)
        if truth.path_G is not None:
            scene.truth_path = np.asarray(truth.path_G, float) @ R_W_G.T
    return scene


def scale_grid(regions: Regions, result: InitResult, R_W_I0, scale, R_I_C, p_I_C):
    """The n x n region outlines on the principal plane in W, labelled with their scales
    (``s<j>=<scale> (±% vs truth)``): (strips [n*n] of [5,3], labels [n*n])."""
    n = int(regions.n)
    (a0, a1), (b0, b1) = np.asarray(regions.bounds, float)
    ea, eb = np.asarray(regions.axes, float)
    c = np.asarray(regions.center, float)
    scales = region_scales(result, n)
    truth_s = result.truth.scale if result.truth is not None else None
    strips, labels = [], []
    for ia in range(n):  # region index ia * n + ib, as ffinit_core.init.regions assigns it
        for ib in range(n):
            lo_a, hi_a = a0 + (a1 - a0) * ia / n, a0 + (a1 - a0) * (ia + 1) / n
            lo_b, hi_b = b0 + (b1 - b0) * ib / n, b0 + (b1 - b0) * (ib + 1) / n
            corners = [(lo_a, lo_b), (hi_a, lo_b), (hi_a, hi_b), (lo_a, hi_b), (lo_a, lo_b)]
            P_C0 = np.array([c + u * ea + v * eb for u, v in corners])
            strips.append(to_world(P_C0, R_W_I0, scale, R_I_C, p_I_C))
            s = scales[ia * n + ib]
            label = f"s{ia * n + ib}={s:.3f}"
            if truth_s:
                label += f" ({100.0 * (s / truth_s - 1.0):+.1f}%)"
            labels.append(label)
    return strips, labels


def region_scales(result: InitResult, n: int) -> np.ndarray:
    """The n*n regional scales: refined when the refinement estimated them, else the linear
    scale in every region (NaN when nothing was estimated)."""
    if result.refined is not None and len(np.atleast_1d(result.refined.scales)) == n * n:
        return np.asarray(result.refined.scales, float)
    s = result.linear.scale if result.linear is not None else float("nan")
    return np.full(n * n, s)


def compare_gravity(results: dict[str, InitResult]) -> dict[str, np.ndarray | None]:
    """Each method's gravity (-g, 1 m) in the W of the first method that estimated one."""
    R_W_I0 = np.eye(3)
    for res in results.values():
        if (res.refined or res.linear) is not None:
            R_W_I0 = display_frame(res)[0]
            break
    out = {}
    for method, res in results.items():
        est = res.refined or res.linear
        out[method] = down_arrow(est.g_I0 if est is not None else None, R_W_I0)
    return out
