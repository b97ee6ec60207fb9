"""Motion blur: the radiance integrated over the exposure along the trajectory.

A frame at time t exposed for T integrates the scene over [t - T/2, t + T/2] (frame times are
mid-exposure; depth stays the mid-exposure depth). The image motion of the scene during the
exposure is measured first: the points seen at mid-exposure (a grid of pixels, their depth)
are projected at both ends of the exposure, and B = the 95th percentile of their
displacements sets how many samples make the blur smooth: N = ceil(B / step) samples, at
most `step` px apart. Of these, n_r = ceil(B / CAST_REACH_PX) <= max_renders (odd, so the
mid-exposure render is one of them) are ray-cast sub-frames at the centres of n_r equal parts
of the exposure; each is spread over its part by m = ceil(N / n_r) warps along its own image
motion (per-pixel flow from its depth, on a coarse grid, bilinearly upsampled):

    L_blur(x) = 1 / (n_r m) sum_j sum_k L_j(x - a_k F_j(x)),    a_k = (k + 1/2) / m - 1/2,

where F_j is the displacement over part j of the point seen at x. Warping is exact for the
image motion of a static scene up to the flow's first-order change over a part and the
coarse flow grid at depth edges; occlusions between parts come from the ray-cast sub-frames.
The cost is bounded: n_r renders and n_r m bilinear lookups per frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from ffinit_core.camera import CameraModel

#: Depth given to pixels without one (sky, rays past 90 degrees) when their motion is
#: measured: far enough to move with the rotation alone.
FAR_M = 1e4
MOTION_STRIDE_PX = 16
#: Image motion one ray-cast sub-frame covers by warps: beyond it another cast (the warps'
#: flow is interpolated across depth edges, so edges may smear wrong by up to half this).
CAST_REACH_PX = 4.0

Pose = tuple[np.ndarray, np.ndarray]  # (R_G_C [3,3], p_G_C [3])


@dataclass(frozen=True)
class BlurInfo:
    """blur_px: median image motion of the scene over the exposure [px]; blur_p95_px: its
    95th percentile (what the sampling follows); renders: ray-cast sub-frames (mid-exposure
    included); samples: blur samples (renders x warps)."""

    blur_px: float
    blur_p95_px: float
    renders: int
    samples: int


def _stride(width: int, height: int, want: int) -> int:
    for s in (want, 8, 4, 2):
        if s <= want and width % s == 0 and height % s == 0:
            return s
    return 1


def _grid_points(
    camera: CameraModel, rays_C: np.ndarray, depth: np.ndarray, stride: int
) -> tuple[np.ndarray, tuple[int, int]]:
    """Points P_C [M,3] seen at the pixel centres of a coarse grid (every stride px, at the
    cell centres cv2.resize interpolates from), with the grid's shape."""
    h, w = camera.height, camera.width
    gh, gw = h // stride, w // stride
    v = np.minimum(np.rint((np.arange(gh) + 0.5) * stride - 0.5).astype(int), h - 1)
    u = np.minimum(np.rint((np.arange(gw) + 0.5) * stride - 0.5).astype(int), w - 1)
    vv, uu = np.meshgrid(v, u, indexing="ij")
    idx = (vv * w + uu).ravel()
    rays = rays_C[idx].astype(np.float64)
    d = depth.reshape(-1)[idx].astype(np.float64)
    ray_z = rays[:, 2]
    dist = np.where((d > 0) & (ray_z > 1e-6), d / np.maximum(ray_z, 1e-6), FAR_M)
    return rays * dist[:, None], (gh, gw)


def _project_at(camera: CameraModel, P_G: np.ndarray, pose: Pose) -> np.ndarray:
    R, p = pose
    uv = camera.project((P_G - p) @ R)  # R^T (P - p), row vectors
    return np.asarray(uv, dtype=np.float64)


def _displacement(camera: CameraModel, P_C: np.ndarray, seen: Pose, a: Pose, b: Pose) -> np.ndarray:
    """Image displacement [M,2] (NaN where a projection fails) from pose a to pose b of the
    points P_C seen from pose `seen`."""
    R, p = seen
    P_G = P_C @ R.T + p
    return _project_at(camera, P_G, b) - _project_at(camera, P_G, a)


def image_motion(
    camera: CameraModel,
    rays_C: np.ndarray,
    depth: np.ndarray,
    seen: Pose,
    a: Pose,
    b: Pose,
    stride: int = MOTION_STRIDE_PX,
) -> np.ndarray:
    """Lengths [M] of the image motion from pose a to b of the scene seen from `seen`, on a
    grid of pixels (every stride px; only finite projections)."""
    P_C, _ = _grid_points(camera, rays_C, depth, _stride(camera.width, camera.height, stride))
    d = np.linalg.norm(_displacement(camera, P_C, seen, a, b), axis=1)
    return d[np.isfinite(d)]


def flow_field(
    camera: CameraModel,
    rays_C: np.ndarray,
    depth: np.ndarray,
    seen: Pose,
    a: Pose,
    b: Pose,
    stride: int = 8,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel image displacement (fx, fy) [H,W] float32 from pose a to b of the points
    seen from `seen`: computed on a coarse grid and bilinearly upsampled (0 where a
    projection fails)."""
    s = _stride(camera.width, camera.height, stride)
    P_C, (gh, gw) = _grid_points(camera, rays_C, depth, s)
    disp = _displacement(camera, P_C, seen, a, b)
    disp[~np.all(np.isfinite(disp), axis=1)] = 0.0
    size = (camera.width, camera.height)
    fx = cv2.resize(disp[:, 0].reshape(gh, gw).astype(np.float32), size, cv2.INTER_LINEAR)
    fy = cv2.resize(disp[:, 1].reshape(gh, gw).astype(np.float32), size, cv2.INTER_LINEAR)
    return fx, fy


def sample_counts(blur_p95_px: float, step_px: float, max_renders: int) -> tuple[int, int]:
    """(n_r ray-cast sub-frames, m warps each): N = ceil(B / step) samples; one cast per
    CAST_REACH_PX of image motion, odd (the mid-exposure render is the middle one) and at
    most max_renders; n_r m >= N."""
    n = max(1, int(np.ceil(blur_p95_px / step_px - 1e-9)))
    n_r = int(np.ceil(blur_p95_px / CAST_REACH_PX - 1e-9))
    n_r = min(max(n_r, 1), n, max_renders)
    if n_r % 2 == 0:
        n_r -= 1
    n_r = max(n_r, 1)
    return n_r, int(np.ceil(n / n_r))


def blurred_radiance(
    render: Callable[[Pose], tuple[np.ndarray, np.ndarray]],
    camera: CameraModel,
    rays_C: np.ndarray,
    pose_at: Callable[[float], Pose],
    t_s: float,
    exposure_s: float,
    mid: tuple[np.ndarray, np.ndarray],
    step_px: float,
    max_renders: int,
) -> tuple[np.ndarray, BlurInfo]:
    """The radiance [H,W] float32 integrated over [t - T/2, t + T/2] (module docstring).

    render(pose) -> (radiance, depth); pose_at(t) -> the camera pose at time t [s];
    mid = render(pose_at(t_s)), already made (it gives the depth and the metering).
    """
    L_mid, D_mid = mid
    half = exposure_s / 2
    motion = image_motion(
        camera, rays_C, D_mid, pose_at(t_s), pose_at(t_s - half), pose_at(t_s + half)
    )
    if motion.size == 0:
        return L_mid, BlurInfo(0.0, 0.0, 1, 1)
    b50, b95 = (float(v) for v in np.percentile(motion, [50, 95]))
    n_r, m = sample_counts(b95, step_px, max_renders)
    if n_r * m == 1:
        return L_mid, BlurInfo(b50, b95, 1, 1)
    part = exposure_s / n_r
    h, w = L_mid.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    acc = np.zeros((h, w), np.float32)
    for j in range(n_r):
        t_j = t_s - half + (j + 0.5) * part
        L_j, D_j = mid if 2 * j + 1 == n_r else render(pose_at(t_j))
        if m == 1:
            acc += L_j
            continue
        fx, fy = flow_field(
            camera, rays_C, D_j, pose_at(t_j), pose_at(t_j - part / 2), pose_at(t_j + part / 2)
        )
        for k in range(m):
            a = np.float32((k + 0.5) / m - 0.5)
            map_x, map_y = u - a * fx, v - a * fy
            acc += cv2.remap(L_j, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    acc *= np.float32(1.0 / (n_r * m))
    return acc, BlurInfo(b50, b95, n_r, n_r * m)
