"""Vectorized ray casting of an analytic scene through a real (distorted) camera model.

The rays of every pixel come from ``CameraModel.unproject_unit`` (so the fisheye's rays
beyond 90 degrees are cast too) and are computed once. Per frame: rotate the rays into G,
intersect every box with the slab test (boxes far off the view cone are culled with their
bounding sphere), keep the nearest hit, shade it from the texture at the hit point (mip
level chosen from the pixel's footprint on the surface, against aliasing), and return the
z-depth in the camera frame (0 = no hit or a ray at or beyond 90 degrees).
"""

from __future__ import annotations

import cv2
import numpy as np

from ffinit_core.camera import CameraModel
from ffinit_core.sim.scene import TEX_SIZE, TEXEL_M, Box, Scene

_FACE_SHADE = np.array([0.88, 0.94, 1.0], dtype=np.float32)  # fixed light: x, y, z faces
# Footprint (texels per pixel) above which mip level 1, 2, 3, 4 is used: level L has no
# wavelength below 4 * 2^L texels, so it is sampled without aliasing up to 2 * 2^L texels.
_MIP_EDGES = np.array([2.0, 4.0, 8.0, 16.0], dtype=np.float32)


class Renderer:
    """Renders (image uint8 [H,W], depth float32 [H,W] metres) of a scene for camera poses."""

    def __init__(self, camera: CameraModel, scene: Scene):
        self.camera = camera
        self.scene = scene
        v, u = np.mgrid[0 : camera.height, 0 : camera.width]
        px = np.stack([u.ravel(), v.ravel()], -1).astype(np.float64)
        rays = camera.unproject_unit(px)
        rays[~np.all(np.isfinite(rays), axis=1)] = [0.0, 0.0, -1.0]
        self.rays_C = rays.astype(np.float32)
        # Angle subtended by one pixel along the ray (for the texture footprint).
        f = float(np.mean(camera.intrinsics[:2]))
        self.pixel_angle = np.float32(1.0 / f)
        boxes = scene.boxes
        self._albedo = np.array([b.albedo for b in boxes], dtype=np.float32)
        self._contrast = np.array([b.contrast for b in boxes], dtype=np.float32)
        self._offset = np.stack([b.offset for b in boxes]).astype(np.float32)
        self._tiles = np.array([b.pattern == "tiles" for b in boxes])
        # Faces along different axes of one box sample different texture patches.
        self._face_off = np.array([[0, 0], [517, 1031], [1277, 263]], dtype=np.float32)

    def render(self, R_G_C: np.ndarray, p_G_C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image and z-depth of the camera at pose (R_G_C [3,3], p_G_C [3])."""
        o = np.asarray(p_G_C, dtype=np.float32)
        d = self.rays_C @ np.asarray(R_G_C, dtype=np.float32).T
        # Structure of arrays: per-component vectors are much faster than reductions over
        # a length-3 axis.
        dc = [np.ascontiguousarray(d[:, k]) for k in range(3)]
        with np.errstate(divide="ignore"):
            inv = [np.float32(1.0) / c for c in dc]
        n = d.shape[0]
        t_best = np.full(n, np.inf, dtype=np.float32)
        axis = np.zeros(n, dtype=np.int8)
        box_id = np.full(n, -1, dtype=np.int16)
        for k, box in enumerate(self.scene.boxes):
            self._intersect(box, k, o, d, inv, t_best, axis, box_id)
        hit = box_id >= 0
        image = np.full(n, self.scene.sky, dtype=np.float32)
        idx = np.nonzero(hit)[0]
        if idx.size:
            image[idx] = self._shade(idx, o, dc, t_best, axis, box_id)
        depth = np.where(hit, t_best * self.rays_C[:, 2], np.float32(0.0))
        depth[depth < 0] = 0.0
        h, w = self.camera.height, self.camera.width
        img = np.clip(np.rint(image), 0, 255).astype(np.uint8)
        return img.reshape(h, w), depth.astype(np.float32).reshape(h, w)

    def _intersect(self, box: Box, k: int, o, d, inv, t_best, axis, box_id) -> None:
        """Slab test of one box; updates the nearest hit (t_best, axis, box_id) in place."""
        lo = box.lo.astype(np.float32) - o
        hi = box.hi.astype(np.float32) - o
        sel = None
        if not box.inside:
            c = (lo + hi) / 2  # relative to the camera
            r = float(np.linalg.norm(hi - lo) / 2)
            dist = float(np.linalg.norm(c))
            if dist > r * 1.0001:
                cos_max = np.sqrt(max(0.0, 1.0 - (r / dist) ** 2))
                sel = np.nonzero(d @ (c / dist) >= cos_max - 1e-4)[0]
                if sel.size == 0:
                    return
        iv = inv if sel is None else [c[sel] for c in inv]
        with np.errstate(invalid="ignore"):
            ta = [lo[j] * iv[j] for j in range(3)]
            tb = [hi[j] * iv[j] for j in range(3)]
        far = [np.fmax(ta[j], tb[j]) for j in range(3)]
        tb_cur = t_best if sel is None else t_best[sel]
        if box.inside:
            t = np.fmin(np.fmin(far[0], far[1]), far[2])
            ax = np.where(
                (far[0] <= far[1]) & (far[0] <= far[2]), 0, np.where(far[1] <= far[2], 1, 2)
            )
            ok = t < tb_cur
        else:
            near = [np.fmin(ta[j], tb[j]) for j in range(3)]
            t = np.fmax(np.fmax(near[0], near[1]), near[2])
            t_exit = np.fmin(np.fmin(far[0], far[1]), far[2])
            ax = np.where(
                (near[0] >= near[1]) & (near[0] >= near[2]), 0, np.where(near[1] >= near[2], 1, 2)
            )
            ok = (t <= t_exit) & (t > 1e-4) & (t < tb_cur)
        upd = np.nonzero(ok)[0] if sel is None else sel[ok]
        t_best[upd] = t[ok]
        axis[upd] = ax[ok]
        box_id[upd] = k

    def _shade(self, idx, o, dc, t_best, axis, box_id) -> np.ndarray:
        """Grey level of the hits idx: albedo + contrast * texture(hit point), face-shaded."""
        t = t_best[idx]
        ax = axis[idx]
        X = [o[j] + t * dc[j][idx] for j in range(3)]
        # In-plane coordinates of the face: x faces (y, z), y faces (x, z), z faces (x, y).
        q0 = np.where(ax == 0, X[1], X[0])
        q1 = np.where(ax == 2, X[1], X[2])
        bid = box_id[idx]
        albedo, contrast = self._albedo[bid], self._contrast[bid]
        off = self._offset[bid] + self._face_off[ax]
        inv_texel = np.float32(1.0 / TEXEL_M)
        uv = np.stack(
            [
                np.mod(q0 * inv_texel + off[:, 0], TEX_SIZE),
                np.mod(q1 * inv_texel + off[:, 1], TEX_SIZE),
            ],
            -1,
        ).astype(np.float32)
        d_ax = np.where(ax == 0, dc[0][idx], np.where(ax == 1, dc[1][idx], dc[2][idx]))
        footprint = t * self.pixel_angle / np.maximum(np.abs(d_ax), np.float32(0.05))
        level = np.digitize(footprint * inv_texel, _MIP_EDGES)
        tex = np.empty(idx.shape[0], dtype=np.float32)
        for lvl in np.unique(level):
            m = level == lvl  # mips keep the full grid, finer scales removed (FFT low-pass)
            tex[m] = _sample(self.scene.mips[lvl], uv[m])
        tiles = self._tiles[bid]
        if np.any(tiles):
            w = np.float32(2 * np.pi / self.scene.tile_m)
            pat = np.tanh(4.0 * np.sin(w * q0[tiles]) * np.sin(w * q1[tiles]))
            tex[tiles] = pat + 0.1 * tex[tiles]
        return (albedo + contrast * tex) * _FACE_SHADE[ax]


def _sample(tex: np.ndarray, uv: np.ndarray, cols: int = 1024) -> np.ndarray:
    """Bilinear, periodic lookup of tex at texel coordinates uv [M,2] (cv2.remap wants maps
    shorter than 32767 per side, so the points are laid out in rows of cols)."""
    m = uv.shape[0]
    rows = -(-m // cols)
    pad = np.zeros((rows * cols, 2), dtype=np.float32)
    pad[:m] = uv
    mx = pad[:, 0].reshape(rows, cols)
    my = pad[:, 1].reshape(rows, cols)
    out = cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    return out.reshape(-1)[:m]
