"""The viser drawing of an ``AttemptScene`` (app/scene.py): the panel's 3D view.

Rerun (app/rerun_sink.py) and viser draw the same scene object with the same colours; viser
gets about every ``SCENE_STRIDE``-th point-map pixel (the browser may render in software).
Node names live under ``/attempt``; ``draw_attempt`` returns the nodes it added or replaced
so the caller removes the rest (nothing of the previous attempt stays).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from app.scene import BLUE, GRAVITY_COLORS, GREEN, METHOD_COLORS, RED, AttemptScene, palette

#: About every SCENE_STRIDE-th pixel of each point map goes into the viser scene.
SCENE_STRIDE = 16
#: Frustum field of view and aspect when the model-grid camera is unknown.
DEFAULT_FOV, DEFAULT_ASPECT = 1.1, 518 / 392


def frustum_shape(grid: Any) -> tuple[float, float]:
    """(vertical fov in rad, width / height) of the model-grid camera."""
    if grid is None:
        return DEFAULT_FOV, DEFAULT_ASPECT
    return float(2 * np.arctan(grid.height / (2 * grid.fy))), float(grid.width / grid.height)


def draw_attempt(scene: Any, geo: AttemptScene, grid: Any = None) -> dict[str, Any]:
    """Add the attempt's nodes to ``scene`` (a viser SceneApi); returns {name: handle}."""
    nodes: dict[str, Any] = {}
    points, frame = geo.points_all_every(SCENE_STRIDE)
    if len(points):
        cols = palette(max(geo.n_keyframes, 1))[frame] // 2 + 100
        name = "/attempt/points/all"
        nodes[name] = scene.add_point_cloud(name, points.astype(np.float32), cols, point_size=0.008)
    if geo.sampled is not None and len(geo.sampled):
        cols = np.where(geo.inlier[:, None], np.array(GREEN), np.array(RED)).astype(np.uint8)
        name = "/attempt/points/sampled"
        nodes[name] = scene.add_point_cloud(
            name, geo.sampled.astype(np.float32), cols, point_size=0.02
        )
    if geo.grid_strips:
        segs = np.concatenate([np.stack([s[:-1], s[1:]], 1) for s in geo.grid_strips])
        name = "/attempt/scale_grid"
        nodes[name] = scene.add_line_segments(
            name, segs.astype(np.float32), (90, 90, 90), thickness=0.004
        )
    for which, vec in geo.gravity.items():
        if vec is not None:
            name = f"/attempt/gravity/{which}"
            nodes[name] = scene.add_arrows(
                name,
                np.array([[np.zeros(3), vec]], np.float32),
                GRAVITY_COLORS[which],
                shaft_radius=0.01,
                head_radius=0.03,
                head_length=0.08,
            )
    if geo.truth_path is not None and len(geo.truth_path) > 1:
        name = "/attempt/truth_path"
        segs = np.stack([geo.truth_path[:-1], geo.truth_path[1:]], 1).astype(np.float32)
        nodes[name] = scene.add_line_segments(name, segs, GREEN, thickness=0.006)
    fov, aspect = frustum_shape(grid)
    for which, (R_W_C, p_W_C) in geo.cameras.items():
        color = BLUE if which == "estimate" else GREEN
        for i in range(len(p_W_C)):
            x, y, z, w = Rotation.from_matrix(R_W_C[i]).as_quat()
            name = f"/attempt/keyframes/{which}/kf{i}"
            nodes[name] = scene.add_camera_frustum(
                name,
                fov,
                aspect,
                scale=0.08,
                color=color,
                wxyz=(w, x, y, z),
                position=p_W_C[i],
                thickness=0.004,
            )
    for method, vec in (geo.compare or {}).items():
        if vec is not None:
            name = f"/attempt/compare/{method}"
            nodes[name] = scene.add_arrows(
                name,
                np.array([[np.zeros(3), vec * 0.9]], np.float32),
                METHOD_COLORS.get(method, (0, 0, 0)),
                shaft_radius=0.006,
                head_radius=0.02,
                head_length=0.06,
            )
    return nodes
