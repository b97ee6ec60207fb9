"""Bilinear sampling of raw images at a model grid's remap positions (the emulator's view of
a frame), in plain numpy float32 so it is bit-reproducible."""

from __future__ import annotations

import numpy as np


class Bilinear:
    """Bilinear sampler of raw images at the grid's remap positions, in plain numpy float32
    (bit-reproducible). Weights and the four neighbours' flat indices are computed once."""

    def __init__(self, map_x: np.ndarray, map_y: np.ndarray, width: int, height: int):
        x = np.clip(map_x, 0, width - 1.0)
        y = np.clip(map_y, 0, height - 1.0)
        x0 = np.minimum(np.floor(x).astype(np.int64), width - 2)
        y0 = np.minimum(np.floor(y).astype(np.int64), height - 2)
        wx = (x - x0).astype(np.float32)
        wy = (y - y0).astype(np.float32)
        idx = y0 * width + x0
        self.weights = [(1 - wx) * (1 - wy), wx * (1 - wy), (1 - wx) * wy, wx * wy]
        self.index = [idx + o for o in (0, 1, width, width + 1)]
        self.positive = [w > 0 for w in self.weights]
        # cells where a neighbour has weight 0 (integral map coordinates, the last row or
        # column): touches() treats them one by one
        self.partial = np.flatnonzero(~np.logical_and.reduce(self.positive)).astype(np.intp)

    def sample(self, img: np.ndarray, where: np.ndarray | None = None) -> np.ndarray:
        """img [h,w] float32 at every grid cell, or at the cells of the mask where (1-D)."""
        flat = img.reshape(-1)
        if where is None:
            w, index = self.weights, self.index
        else:
            w = [wk[where] for wk in self.weights]
            index = [ik[where] for ik in self.index]
        out = w[0] * np.take(flat, index[0])
        for wk, ik in zip(w[1:], index[1:], strict=True):
            out += wk * np.take(flat, ik)
        return out

    def touches(self, mask: np.ndarray) -> np.ndarray:
        """bool [H,W]: a neighbour with a non-zero weight is set in mask [h,w], i.e. exactly
        sample(mask as 0 / 1) > 0 (a sum of non-negative terms is 0 only if all are)."""
        # any of the 2x2 neighbours (x0, y0) .. (x0 + 1, y0 + 1), one gather per cell
        quad = mask.copy()
        quad[:, :-1] |= mask[:, 1:]
        quad[:-1, :] |= quad[1:, :].copy()
        out = np.take(quad.reshape(-1), self.index[0])
        if self.partial.size:  # only the neighbours of positive weight count there
            flat, cells = mask.reshape(-1), self.partial
            hit = np.zeros(cells.size, bool)
            for pk, ik in zip(self.positive, self.index, strict=True):
                hit |= pk.reshape(-1)[cells] & flat[ik.reshape(-1)[cells]]
            out.reshape(-1)[cells] = hit
        return out
