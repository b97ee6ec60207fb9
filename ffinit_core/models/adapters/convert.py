"""Pure-numpy conversion of a real model's outputs to the point-map protocol (DESIGN §5).

Every real model returns its geometry in its own frame and format: Depth Anything 3 a depth
map per view with world-to-camera extrinsics and intrinsics; VGGT world points in the first
camera (plus depth and poses); π³ / Pi3X world points in an arbitrary frame with
camera-to-world poses. The protocol wants, for each keyframe, the points in the **C0 optical
frame** (x right, y down, z forward; one unknown scale for the window), a confidence >= 0
with invalid cells 0, on the model grid. These functions do that, with no torch, so they are
tested on known geometric cases.

Pose conventions: ``T_C_W`` maps world points into a camera (OpenCV "extrinsic",
world-to-camera), ``T_W_C`` is its inverse (camera-to-world, a "pose"). 3x4 inputs are taken
as the top of a 4x4.
"""

from __future__ import annotations

import numpy as np

#: Confidence of VGGT-style models is 1 + exp(logit) >= 1; the protocol's thresholds
#: (TUM-VI 1.1, EuRoC 1.2) are on that scale. A probability p = sigmoid(logit) (π³) maps to
#: the same scale by 1 / (1 - p) = 1 + exp(logit); clipped to keep float32 finite.
MAX_CONF = 1e6


def as_4x4(T: np.ndarray) -> np.ndarray:
    """[..., 3, 4] or [..., 4, 4] rigid transforms -> [..., 4, 4] float64."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape[-2:] == (4, 4):
        return T
    if T.shape[-2:] != (3, 4):
        raise ValueError(f"expected [...,3,4] or [...,4,4] transforms, got {T.shape}")
    out = np.zeros((*T.shape[:-2], 4, 4))
    out[..., :3, :] = T
    out[..., 3, 3] = 1.0
    return out


def invert_rigid(T: np.ndarray) -> np.ndarray:
    """Inverse of [..., 4, 4] (or 3x4) transforms.

    A general 4x4 inverse, not R^T: models output rotations in float32 (or from a quaternion
    head) that are orthonormal only to ~1e-7, and re-anchoring must map frame 0 onto itself
    exactly (T_C0_W T_W_C0 = I), else its points leave their pixel rays.
    """
    return np.linalg.inv(as_4x4(T))


def apply_transform(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """T [4,4] applied to points [..., 3]."""
    T = as_4x4(T)
    return points @ T[:3, :3].T + T[:3, 3]


def unproject_depth(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """z-depth [N,H,W] with K [3,3] or [N,3,3] -> points in each own camera [N,H,W,3].

    Pixel centres at integer coordinates (OpenCV): cell (r, c) is the ray through (c, r).
    """
    depth = np.asarray(depth, dtype=np.float64)
    n, h, w = depth.shape
    K = np.broadcast_to(np.asarray(K, dtype=np.float64), (n, 3, 3))
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    out = np.empty((n, h, w, 3))
    for i in range(n):
        fx, fy, cx, cy = K[i, 0, 0], K[i, 1, 1], K[i, 0, 2], K[i, 1, 2]
        out[i, ..., 0] = (u - cx) / fx * depth[i]
        out[i, ..., 1] = (v - cy) / fy * depth[i]
        out[i, ..., 2] = depth[i]
    return out


def camera_points_to_C0(points_Ci: np.ndarray, T_W_Ci: np.ndarray) -> np.ndarray:
    """Points of each frame in its own camera [N,H,W,3] + poses T_W_Ci [N,4,4] -> C0.

    p_C0 = T_C0_W T_W_Ci p_Ci: the world frame of the model drops out, only relative poses
    count, so it does not matter where (or at which frame) the model anchors its world.
    """
    T_W_Ci = as_4x4(T_W_Ci)
    T_C0_W = invert_rigid(T_W_Ci[0])
    return np.stack(
        [apply_transform(T_C0_W @ T_W_Ci[i], points_Ci[i]) for i in range(len(points_Ci))]
    )


def world_points_to_C0(points_W: np.ndarray, T_W_C0: np.ndarray) -> np.ndarray:
    """World points [N,H,W,3] + pose of the first keyframe T_W_C0 -> points in C0."""
    return apply_transform(invert_rigid(T_W_C0), np.asarray(points_W, dtype=np.float64))


def depth_to_C0(depth: np.ndarray, K: np.ndarray, T_Ci_W: np.ndarray) -> np.ndarray:
    """Depth [N,H,W] + intrinsics + world-to-camera extrinsics [N,3|4,4] -> points in C0."""
    return camera_points_to_C0(unproject_depth(depth, K), invert_rigid(T_Ci_W))


def camera_poses_meta(T_W_Ci: np.ndarray) -> dict:
    """The protocol's camera poses (``Prediction.meta`` R_C0_Ci [N,3,3], p_C0_Ci [N,3], in the
    map's units) from camera-to-world poses [N,3|4,4]: T_C0_Ci = T_W_C0^-1 T_W_Ci, the same
    re-anchoring as the points (LC aligns them with the IMU; the baselines' depth uses them)."""
    T_W_Ci = as_4x4(T_W_Ci)
    T_C0_Ci = invert_rigid(T_W_Ci[0])[None] @ T_W_Ci
    return {"R_C0_Ci": T_C0_Ci[:, :3, :3].tolist(), "p_C0_Ci": T_C0_Ci[:, :3, 3].tolist()}


def conf_from_logits(logits: np.ndarray) -> np.ndarray:
    """Logits -> 1 + exp(logit), the VGGT confidence scale (>= 1)."""
    return 1.0 + np.exp(np.minimum(np.asarray(logits, dtype=np.float64), np.log(MAX_CONF)))


def conf_from_probability(p: np.ndarray) -> np.ndarray:
    """Probability sigmoid(logit) in [0, 1] -> 1 / (1 - p) = 1 + exp(logit) (>= 1)."""
    p = np.clip(np.asarray(p, dtype=np.float64), 0.0, 1.0 - 1.0 / MAX_CONF)
    return 1.0 / (1.0 - p)


def finalize(
    points_C0: np.ndarray, conf: np.ndarray, points_own_z: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Protocol arrays: float32 points, float32 conf >= 0 with invalid cells set to 0.

    Invalid: non-finite point or confidence, an all-zero point, conf <= 0, and (when the
    depth in each frame's own camera is given) a point not in front of its own camera.
    Invalid points are set to 0 so that no NaN leaves the adapter.
    """
    points_C0 = np.asarray(points_C0, dtype=np.float64)
    conf = np.asarray(conf, dtype=np.float64)
    if conf.shape != points_C0.shape[:-1]:
        raise ValueError(f"conf shape {conf.shape} does not match points {points_C0.shape}")
    invalid = ~np.isfinite(points_C0).all(axis=-1) | ~np.isfinite(conf) | (conf <= 0)
    invalid |= np.all(points_C0 == 0, axis=-1)
    if points_own_z is not None:
        z = np.asarray(points_own_z, dtype=np.float64)
        invalid |= ~np.isfinite(z) | (z <= 0)
    conf = np.where(invalid, 0.0, conf)
    points_C0 = np.where(invalid[..., None], 0.0, points_C0)
    return points_C0.astype(np.float32), conf.astype(np.float32)


def resize_nearest(arr: np.ndarray, height: int, width: int) -> np.ndarray:
    """[N,h,w,...] -> [N,height,width,...] by nearest cell (no blending across depth edges).

    Used only when a model's output resolution differs from the model grid; cell centres
    are matched (align-corners = False), the same rule OpenCV's INTER_NEAREST_EXACT uses.
    """
    arr = np.asarray(arr)
    h, w = arr.shape[1:3]
    if (h, w) == (height, width):
        return arr
    rows = np.minimum(((np.arange(height) + 0.5) * h / height).astype(int), h - 1)
    cols = np.minimum(((np.arange(width) + 0.5) * w / width).astype(int), w - 1)
    return arr[:, rows][:, :, cols]


def on_grid(camera, *arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    """Each [N,h,w,...] array brought to the model grid's size (``resize_nearest``)."""
    return tuple(resize_nearest(a, camera.height, camera.width) for a in arrays)


def scale_intrinsics(K: np.ndarray, from_hw: tuple[int, int], to_hw: tuple[int, int]) -> np.ndarray:
    """K [..,3,3] of an image of size from_hw expressed for size to_hw (pixel centres kept)."""
    K = np.array(K, dtype=np.float64)
    sy = to_hw[0] / from_hw[0]
    sx = to_hw[1] / from_hw[1]
    K[..., 0, 0] *= sx
    K[..., 1, 1] *= sy
    K[..., 0, 2] = (K[..., 0, 2] + 0.5) * sx - 0.5
    K[..., 1, 2] = (K[..., 1, 2] + 0.5) * sy - 0.5
    return K


def gray_to_rgb01(images: np.ndarray) -> np.ndarray:
    """uint8 [N,H,W] (grey) or [N,H,W,3] -> float32 [N,3,H,W] in [0, 1], the models' input."""
    images = np.asarray(images)
    if images.ndim == 3:
        images = np.repeat(images[..., None], 3, axis=-1)
    if images.ndim != 4 or images.shape[-1] != 3:
        raise ValueError(f"expected [N,H,W] or [N,H,W,3] images, got {images.shape}")
    return np.ascontiguousarray(images.transpose(0, 3, 1, 2), dtype=np.float32) / 255.0
