"""Vectorized ray casting of an analytic scene through a real (distorted) camera model.

The rays of every pixel come from ``CameraModel.unproject_unit`` (so the fisheye's rays
beyond 90 degrees are cast too) and are computed once. Per frame: rotate the rays into G,
intersect every box with the slab test, keep the nearest hit, shade it from the texture at
the hit point, and return the z-depth in the camera frame (0 = no hit, or a ray at or beyond
90 degrees from the optical axis).

Speed: pixels are stored tile by tile (16 x 16), and a box is only tested against the tiles
whose bounding cone meets the box's bounding sphere. The texture's mip levels are packed in
one atlas so that a single bilinear lookup shades every pixel at its own level (chosen from
the pixel's footprint on the surface, against aliasing).
"""

from __future__ import annotations

import cv2
import numpy as np

from ffinit_core.camera import CameraModel
from ffinit_core.sim.scene import TEX_SIZE, TEXEL_M, Box, Scene

_FACE_SHADE = np.array([0.88, 0.94, 1.0], dtype=np.float32)  # fixed light: x, y, z faces
# Footprint (texels per pixel) above which mip level 1, 2, 3, 4 is used: level L has no
# wavelength below 4 * 2^L texels, so it is sampled without aliasing up to 2 * 2^L texels.
_MIP_EDGES = (2.0, 4.0, 8.0, 16.0)
_TILE = 16


def _tile_size(width: int, height: int) -> int:
    for s in (_TILE, 8, 4, 2):
        if width % s == 0 and height % s == 0:
            return s
    return 1


def _mip_atlas(mips: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All mip levels in one image, each with one wrapped extra row and column so that
    bilinear lookups at the level's edge read the periodic neighbour. Returns the atlas and
    the per-level x and y offsets."""
    n = mips[0].shape[0]
    atlas = np.zeros((n + 1, n + 1 + n // 2 + 1), dtype=np.float32)
    ox, oy = np.zeros(len(mips), np.float32), np.zeros(len(mips), np.float32)
    y = 0
    for lvl, m in enumerate(mips):
        s = m.shape[0]
        padded = np.pad(m, ((0, 1), (0, 1)), mode="wrap")
        x0, y0 = (0, 0) if lvl == 0 else (n + 1, y)
        atlas[y0 : y0 + s + 1, x0 : x0 + s + 1] = padded
        ox[lvl], oy[lvl] = x0, y0
        if lvl > 0:
            y += s + 1
    return atlas, ox, oy


class Renderer:
    """Renders (image uint8 [H,W], depth float32 [H,W] metres) of a scene for camera poses."""

    def __init__(self, camera: CameraModel, scene: Scene):
        self.camera = camera
        self.scene = scene
        h, w = camera.height, camera.width
        ts = _tile_size(w, h)
        self._tile_px = ts * ts
        # Tile-major pixel order: tile t holds pixels t * ts^2 ... (t + 1) * ts^2 - 1.
        v, u = np.mgrid[0:h, 0:w]
        tile_of = (v // ts) * (w // ts) + (u // ts)
        order = np.lexsort((((v % ts) * ts + (u % ts)).ravel(), tile_of.ravel()))
        self._order = order  # tile-major index -> row-major index
        self._unorder = np.argsort(order)  # row-major index -> tile-major index
        px = np.stack([u.ravel()[order], v.ravel()[order]], -1).astype(np.float64)
        rays = camera.unproject_unit(px)
        rays[~np.all(np.isfinite(rays), axis=1)] = [0.0, 0.0, -1.0]
        self.rays_C = rays[self._unorder].astype(np.float32)  # row-major, for users
        self._rc = [np.ascontiguousarray(rays[:, k], dtype=np.float32) for k in range(3)]
        # Bounding cone of every tile: mean direction and the largest angle to its rays.
        tiles = rays.reshape(-1, self._tile_px, 3)
        centre = tiles.mean(axis=1)
        centre /= np.linalg.norm(centre, axis=1, keepdims=True)
        cos = np.clip(np.einsum("tpk,tk->tp", tiles, centre), -1.0, 1.0)
        self._tile_dir = centre
        self._tile_angle = np.arccos(cos.min(axis=1)) + 1e-4
        # Angle subtended by one pixel along the ray (for the texture footprint).
        self.pixel_angle = np.float32(1.0 / float(np.mean(camera.intrinsics[:2])))
        boxes = scene.boxes
        face_off = np.array([[0, 0], [517, 1031], [1277, 263]], dtype=np.float32)
        offset = np.stack([b.offset for b in boxes]).astype(np.float32)
        # Tables indexed by box * 3 + face axis (faces of one box sample different patches).
        off = (offset[:, None, :] + face_off[None]).reshape(-1, 2)
        self._off_u, self._off_v = off[:, 0].copy(), off[:, 1].copy()
        shade = np.tile(_FACE_SHADE, len(boxes))
        self._base3 = np.repeat([b.albedo for b in boxes], 3).astype(np.float32) * shade
        self._gain3 = np.repeat([b.contrast for b in boxes], 3).astype(np.float32) * shade
        self._tiles3 = np.repeat([b.pattern == "tiles" for b in boxes], 3)
        self._atlas, self._mip_ox, self._mip_oy = _mip_atlas(scene.mips)
        self._mip_scale = np.array([2.0**-k for k in range(len(scene.mips))], np.float32)

    def render(self, R_G_C: np.ndarray, p_G_C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image (uint8) and z-depth of the camera at pose (R_G_C [3,3], p_G_C [3])."""
        image, depth = self.render_radiance(R_G_C, p_G_C)
        return np.clip(np.rint(image), 0, 255).astype(np.uint8), depth

    def render_radiance(
        self, R_G_C: np.ndarray, p_G_C: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Radiance float32 [H,W] (grey levels before rounding: the image at the rig's
        reference exposure, sim/imaging.py) and z-depth float32 [H,W] at pose (R_G_C, p_G_C)."""
        o = np.asarray(p_G_C, dtype=np.float32)
        R = np.asarray(R_G_C, dtype=np.float32)
        rc = self._rc
        # Structure of arrays: per-component vectors are much faster than [N,3] reductions.
        dc = [R[k, 0] * rc[0] + R[k, 1] * rc[1] + R[k, 2] * rc[2] for k in range(3)]
        with np.errstate(divide="ignore"):
            inv = [np.float32(1.0) / c for c in dc]
        n = rc[0].shape[0]
        t_best = np.full(n, np.inf, dtype=np.float32)
        axis = np.zeros(n, dtype=np.int8)
        box_id = np.full(n, -1, dtype=np.int16)
        tile_dir_G = self._tile_dir @ np.asarray(R_G_C, dtype=np.float64).T
        for k, box in enumerate(self.scene.boxes):
            sel = None if box.inside else self._candidates(box, o, tile_dir_G)
            if sel is None or sel.size:
                self._intersect(box, k, o, inv, sel, t_best, axis, box_id)
        hit = box_id >= 0
        image = np.full(n, self.scene.sky, dtype=np.float32)
        if np.any(hit):
            image = np.where(hit, self._shade(hit, o, dc, t_best, axis, box_id), image)
        depth = np.where(hit, t_best * rc[2], np.float32(0.0))
        depth[depth < 0] = 0.0
        h, w = self.camera.height, self.camera.width
        img = image.astype(np.float32, copy=False)[self._unorder]
        return img.reshape(h, w), depth[self._unorder].astype(np.float32).reshape(h, w)

    def _candidates(self, box: Box, o: np.ndarray, tile_dir_G: np.ndarray) -> np.ndarray | None:
        """Pixels (tile-major indices) whose tile cone meets the box's bounding sphere;
        None for all pixels (camera inside the sphere)."""
        c = (box.lo + box.hi) / 2 - o
        r = float(np.linalg.norm(box.hi - box.lo) / 2)
        dist = float(np.linalg.norm(c))
        if dist <= r * 1.0001:
            return None
        rho = np.arcsin(r / dist)
        ang = np.arccos(np.clip(tile_dir_G @ (c / dist), -1.0, 1.0))
        tiles = np.nonzero(ang <= self._tile_angle + rho)[0]
        tp = self._tile_px
        return (tiles[:, None] * tp + np.arange(tp)[None, :]).ravel()

    @staticmethod
    def _intersect(box: Box, k: int, o, inv, sel, t_best, axis, box_id) -> None:
        """Slab test of one box; updates the nearest hit (t_best, axis, box_id) in place."""
        lo = box.lo.astype(np.float32) - o
        hi = box.hi.astype(np.float32) - o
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
        if sel is None:  # masked copies: much faster than scattering every pixel
            np.copyto(t_best, t, where=ok)
            np.copyto(axis, ax, where=ok, casting="unsafe")
            np.copyto(box_id, k, where=ok, casting="unsafe")
            return
        upd = sel[ok]
        t_best[upd] = t[ok]
        axis[upd] = ax[ok]
        box_id[upd] = k

    def _shade(self, hit, o, dc, t_best, axis, box_id) -> np.ndarray:
        """Grey level of every pixel: (albedo + contrast * texture(hit point)) * face shade
        (computed on whole images: cheaper than gathering the hit pixels)."""
        t = np.where(hit, t_best, np.float32(0.0))
        is0, is2 = axis == 0, axis == 2
        X = [o[j] + t * dc[j] for j in range(3)]
        # In-plane coordinates of the face: x faces (y, z), y faces (x, z), z faces (x, y).
        q0 = np.where(is0, X[1], X[0])
        q1 = np.where(is2, X[1], X[2])
        code = np.maximum(box_id, 0).astype(np.int32) * 3 + axis
        inv_texel = np.float32(1.0 / TEXEL_M)
        u = q0 * inv_texel + self._off_u[code]
        v = q1 * inv_texel + self._off_v[code]
        # Periodic texture: wrap into [0, TEX_SIZE).
        u -= np.floor(u * np.float32(1.0 / TEX_SIZE)) * np.float32(TEX_SIZE)
        v -= np.floor(v * np.float32(1.0 / TEX_SIZE)) * np.float32(TEX_SIZE)
        d_ax = np.abs(np.where(is0, dc[0], np.where(is2, dc[2], dc[1])))
        footprint = t * (self.pixel_angle * inv_texel) / np.maximum(d_ax, np.float32(0.05))
        level = np.zeros(t.shape, dtype=np.int8)
        for edge in _MIP_EDGES:
            level += footprint > edge
        s = self._mip_scale[level]
        tex = _lookup(self._atlas, u * s + self._mip_ox[level], v * s + self._mip_oy[level])
        tiles = self._tiles3[code] & hit
        if np.any(tiles):
            k = np.float32(2 * np.pi / self.scene.tile_m)
            pat = np.tanh(np.float32(4.0) * np.sin(k * q0) * np.sin(k * q1))
            tex = np.where(tiles, pat + np.float32(0.1) * tex, tex)
        return self._base3[code] + self._gain3[code] * tex


def _lookup(img: np.ndarray, x: np.ndarray, y: np.ndarray, cols: int = 1024) -> np.ndarray:
    """Bilinear samples of img at (x, y) [M] (cv2.remap wants maps shorter than 32767 per
    side, so the points are laid out in rows of cols)."""
    m = x.shape[0]
    rows = -(-m // cols)
    if rows * cols != m:
        x = np.concatenate([x, np.zeros(rows * cols - m, np.float32)])
        y = np.concatenate([y, np.zeros(rows * cols - m, np.float32)])
    out = cv2.remap(
        img,
        x.reshape(rows, cols),
        y.reshape(rows, cols),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    return out.reshape(-1)[:m]
