"""Regional scale grid of the FF refinement (paper §Nonlinear Refinement, DESIGN.md §5).

A single scale is exact only when the model's depth error is a pure similarity; real models
err differently in different parts of the scene. The refinement therefore gives each cell of
an n x n grid its own scale. The grid lies on the principal plane of the inlier points in C0:
PCA of the points, the plane of the two largest axes (a, b), bounds min/max of the projected
coordinates widened by 1 % of their extent on each side.

Region index order: ``index = ia * n + ib`` with ``ia`` the cell along axis a (the largest
principal axis, slow) and ``ib`` along axis b (fast), each counted from the minimum bound.
"""

from __future__ import annotations

import numpy as np

from ffinit_core.errors import ConfigError
from ffinit_core.init.records import Regions

#: Bounds are widened by this fraction of the extent on each side.
BOUNDS_MARGIN = 0.01


def compute_regions(points_C0: np.ndarray, n: int) -> Regions:
    """PCA grid of n x n regions over points_C0 [M,3]; every point gets its region index."""
    if not 1 <= int(n) <= 5:
        raise ConfigError("grid_n", n, "a grid side from 1 to 5")
    P = np.asarray(points_C0, dtype=np.float64).reshape(-1, 3)
    if P.shape[0] == 0:
        raise ConfigError("points_C0", "0 points", "at least one inlier point for the regions")
    center = P.mean(axis=0)
    if P.shape[0] >= 3:
        # Right singular vectors of the centred points are the principal axes, largest first.
        _, _, Vt = np.linalg.svd(P - center, full_matrices=False)
        axes = Vt[:2].copy()
        if axes.shape[0] < 2:
            axes = np.eye(3)[:2]
    else:
        axes = np.eye(3)[:2]
    coords = (P - center) @ axes.T
    lo, hi = coords.min(axis=0), coords.max(axis=0)
    margin = BOUNDS_MARGIN * np.maximum(hi - lo, 1e-12)
    bounds = np.stack([lo - margin, hi + margin], axis=1)
    regions = Regions(int(n), center, axes, bounds, np.zeros(P.shape[0], dtype=np.int64))
    regions.index = assign_regions(regions, P)
    return regions


def assign_regions(regions: Regions, points_C0: np.ndarray) -> np.ndarray:
    """Region index [M] of any points in C0 (points outside the bounds go to the edge cell)."""
    P = np.asarray(points_C0, dtype=np.float64).reshape(-1, 3)
    coords = (P - regions.center) @ regions.axes.T
    lo, hi = regions.bounds[:, 0], regions.bounds[:, 1]
    cell = np.floor((coords - lo) / (hi - lo) * regions.n).astype(np.int64)
    cell = np.clip(cell, 0, regions.n - 1)
    return cell[:, 0] * regions.n + cell[:, 1]


def neighbour_pairs(n: int) -> np.ndarray:
    """4-neighbour region pairs [P,2] (j < l) of an n x n grid, for the smoothness residuals."""
    pairs = []
    for ia in range(n):
        for ib in range(n):
            j = ia * n + ib
            if ib + 1 < n:
                pairs.append((j, j + 1))
            if ia + 1 < n:
                pairs.append((j, j + n))
    return np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
