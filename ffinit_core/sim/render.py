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
        self._rays_soa = [np.ascontiguousarray(self.rays_C[:, k]) for k in range(3)]
        # Angle subtended by one pixel along the ray (for the texture footprint).
        f = float(np.mean(camera.intrinsics[:2]))
        self.pixel_angle = np.float32(1.0 / f)
        boxes = scene.boxes
        self._albedo = np.array([b.albedo for b in boxes], dtype=np.float32)
        self._contrast = np.array([b.contrast for b in boxes], dtype=np.float32)
        self._offset = np.stack([b.offset for b in boxes]).astype(np.float32)
        self._tiles = np.array([b.pattern == "tiles" for b in boxes])
        # Faces along different axes of one box sample different texture patches.
        face_off = np.array([[0, 0], [517, 1031], [1277, 263]], dtype=np.float32)
        # Tables indexed by box * 3 + face axis.
        off = (self._offset[:, None, :] + face_off[None]).reshape(-1, 2)
        self._off_u, self._off_v = off[:, 0].copy(), off[:, 1].copy()
        self._albedo3 = np.repeat(self._albedo, 3)
        self._contrast3 = np.repeat(self._contrast, 3)
        self._shade3 = np.tile(_FACE_SHADE, len(boxes))

    def render(self, R_G_C: np.ndarray, p_G_C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image and z-depth of the camera at pose (R_G_C [3,3], p_G_C [3])."""
        o = np.asarray(p_G_C, dtype=np.float32)
        R = np.asarray(R_G_C, dtype=np.float32)
        rc = self._rays_soa
        # Structure of arrays: per-component vectors are much faster than reductions over
        # a length-3 axis.
        dc = [R[k, 0] * rc[0] + R[k, 1] * rc[1] + R[k, 2] * rc[2] for k in range(3)]
        with np.errstate(divide="ignore"):
            inv = [np.float32(1.0) / c for c in dc]
        n = rc[0].shape[0]
        t_best = np.full(n, np.inf, dtype=np.float32)
        axis = np.zeros(n, dtype=np.int8)
        box_id = np.full(n, -1, dtype=np.int16)
        for k, box in enumerate(self.scene.boxes):
            self._intersect(box, k, o, dc, inv, t_best, axis, box_id)
        hit = box_id >= 0
        image = np.full(n, self.scene.sky, dtype=np.float32)
        if np.any(hit):
            image = np.where(hit, self._shade(hit, o, dc, t_best, axis, box_id), image)
        depth = np.where(hit, t_best * self.rays_C[:, 2], np.float32(0.0))
        depth[depth < 0] = 0.0
        h, w = self.camera.height, self.camera.width
        img = np.clip(np.rint(image), 0, 255).astype(np.uint8)
        return img.reshape(h, w), depth.astype(np.float32).reshape(h, w)

    def _intersect(self, box: Box, k: int, o, dc, inv, t_best, axis, box_id) -> None:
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
                e = c / dist
                cos_ray = e[0] * dc[0] + e[1] * dc[1] + e[2] * dc[2]
                sel = np.nonzero(cos_ray >= cos_max - 1e-4)[0]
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

    def _shade(self, hit, o, dc, t_best, axis, box_id) -> np.ndarray:
        """Grey level of every pixel: albedo + contrast * texture(hit point), face-shaded
        (computed on whole images: cheaper than gathering the hit pixels)."""
        h, w = self.camera.height, self.camera.width
        t = np.where(hit, t_best, np.float32(0.0))
        X = [o[j] + t * dc[j] for j in range(3)]
        is0, is2 = axis == 0, axis == 2
        # In-plane coordinates of the face: x faces (y, z), y faces (x, z), z faces (x, y).
        q0 = np.where(is0, X[1], X[0])
        q1 = np.where(is2, X[1], X[2])
        code = np.maximum(box_id, 0).astype(np.int32) * 3 + axis
        inv_texel = np.float32(1.0 / TEXEL_M)
        u = q0 * inv_texel + self._off_u[code]
        v = q1 * inv_texel + self._off_v[code]
        # Periodic texture: wrap into [0, TEX_SIZE) (cv2.remap's fixed point needs |x| < 2^15).
        size = np.float32(TEX_SIZE)
        u -= np.floor(u * np.float32(1.0 / TEX_SIZE)) * size
        v -= np.floor(v * np.float32(1.0 / TEX_SIZE)) * size
        u, v = u.reshape(h, w), v.reshape(h, w)
        d_ax = np.where(is0, dc[0], np.where(is2, dc[2], dc[1]))
        footprint = t * (self.pixel_angle * inv_texel) / np.maximum(np.abs(d_ax), 0.05)
        level = np.digitize(footprint, _MIP_EDGES).reshape(h, w)
        present = np.bincount(level[hit.reshape(h, w)].ravel(), minlength=5)
        tex = None
        for lvl in np.nonzero(present)[0]:
            k = np.float32(1.0 / 2**lvl)  # level lvl has 2^lvl fewer texels per side
            t_l = cv2.remap(
                self.scene.mips[lvl], u * k, v * k, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP
            )
            tex = t_l if tex is None else np.where(level == lvl, t_l, tex)
        tex = np.zeros((h, w), np.float32) if tex is None else tex
        tex = tex.reshape(-1)
        tiles = self._tiles[code // 3] & hit
        if np.any(tiles):
            k = np.float32(2 * np.pi / self.scene.tile_m)
            pat = np.tanh(4.0 * np.sin(k * q0[tiles]) * np.sin(k * q1[tiles]))
            tex[tiles] = pat + 0.1 * tex[tiles]
        return (self._albedo3[code] + self._contrast3[code] * tex) * self._shade3[code]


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
