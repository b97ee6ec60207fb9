"""A machine-readable attempt number in the Rerun viewer: how far the viewer trails the panel.

The web viewer draws everything on a canvas, so a browser test cannot read the attempt it
shows from the page. With ``ffinit-viz --viewer-marker`` the sink logs, as the last op of
every attempt, a tiny image (``diagnostics/marker``) that spells the attempt number in
``BITS`` black / white cells between magenta guard cells, and the layout gets a view of it.
``read_marker`` finds the guards in a screenshot and reads the cells back. The attempt the
viewer draws is then compared with the status' ``data-attempt`` (benchmarks/bench_viewer_lag.py,
tests/test_browser_viz.py).
"""

from __future__ import annotations

import numpy as np

BITS = 16
GUARD = (255, 0, 255)
#: Rows of the marker image: guard row, data row, guard row.
ROWS = 3


def marker_image(attempt: int) -> np.ndarray:
    """[ROWS, BITS + 2, 3] uint8: magenta frame, the attempt's bits (MSB first) in the middle
    row, white = 1, black = 0."""
    img = np.empty((ROWS, BITS + 2, 3), np.uint8)
    img[:] = GUARD
    bits = [(int(attempt) >> (BITS - 1 - k)) & 1 for k in range(BITS)]
    img[1, 1:-1] = np.array([[255, 255, 255] if b else [0, 0, 0] for b in bits], np.uint8)
    return img


def read_marker(rgb: np.ndarray) -> int | None:
    """The attempt number of the marker in a screenshot [H, W, 3] (uint8), or None when no
    marker is visible. The magenta guard pixels give the image's extent; each cell is read at
    its centre."""
    rgb = np.asarray(rgb)[..., :3].astype(int)
    guard = (
        (np.abs(rgb[..., 0] - GUARD[0]) < 40)
        & (rgb[..., 1] < 60)
        & (np.abs(rgb[..., 2] - GUARD[2]) < 40)
    )
    rows, cols = np.nonzero(guard)
    if rows.size < 4 * (BITS + 2):
        return None
    top, bottom, left, right = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    if bottom - top < ROWS or right - left < BITS + 2:
        return None
    cell_w = (right - left) / (BITS + 2)
    y = int(top + (bottom - top) / 2)
    value = 0
    for k in range(BITS):
        x = int(left + (k + 1.5) * cell_w)
        r, g, b = rgb[y, x]
        if abs(r - g) > 40 or abs(g - b) > 40:  # not grey: partly covered or not the marker
            return None
        value = (value << 1) | int((r + g + b) / 3 > 127)
    return value
