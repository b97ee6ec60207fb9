"""The model's depth at the tracked features (Dep.(AB), Dep.(Const.)): the per-keyframe depth
maps of the prediction (models.base.depth_maps) read at each observation's model-grid pixel.

An observation's normalized coordinates (x/z, y/z in its camera) are the same whichever
images the tracker followed, so its model-grid pixel is K_grid [x, y, 1]; the depth there is
the bilinear interpolation of the four neighbouring cells, NaN outside the grid or when a
neighbour has no depth (a cell below the confidence threshold, sky, off the raw image).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ffinit_core.baselines.records import DepthPriors


def bilinear(image: np.ndarray, px: np.ndarray) -> np.ndarray:
    """image [H,W] at sub-pixel positions px [M,2] (u, v); NaN outside or next to a NaN."""
    H, W = image.shape
    u, v = px[:, 0], px[:, 1]
    out = np.full(px.shape[0], np.nan)
    ok = np.isfinite(u) & np.isfinite(v) & (u >= 0) & (v >= 0) & (u <= W - 1) & (v <= H - 1)
    u0 = np.minimum(np.floor(u[ok]).astype(int), W - 2)
    v0 = np.minimum(np.floor(v[ok]).astype(int), H - 2)
    fu, fv = u[ok] - u0, v[ok] - v0
    out[ok] = ((1 - fu) * (1 - fv) * image[v0, u0] + fu * (1 - fv) * image[v0, u0 + 1]
               + (1 - fu) * fv * image[v0 + 1, u0] + fu * fv * image[v0 + 1, u0 + 1])  # fmt: skip
    return out


def observation_depths(
    uv: np.ndarray, depth: np.ndarray, grid: Any
) -> tuple[np.ndarray, np.ndarray]:
    """(depth [T,N] of every observation, its model-grid pixel [T,N,2]); NaN where none.

    uv [T,N,2] normalized observations at the N keyframes; depth [N,H,W] the keyframes'
    depth maps on the model grid ``grid`` (camera.PinholeGrid)."""
    px = np.stack([grid.fx * uv[..., 0] + grid.cx, grid.fy * uv[..., 1] + grid.cy], axis=-1)
    d = np.full(uv.shape[:2], np.nan)
    for i in range(uv.shape[1]):
        seen = np.isfinite(uv[:, i, 0])
        if np.any(seen):
            d[seen, i] = bilinear(depth[i], px[seen, i])
    d[~(d > 0)] = np.nan
    return d, px


def depth_priors(d: np.ndarray, px: np.ndarray) -> DepthPriors:
    """The stage record of the observations with a depth."""
    t, i = np.nonzero(np.isfinite(d))
    return DepthPriors(t, i, px[t, i], d[t, i])
