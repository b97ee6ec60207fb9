"""``mav0/cam0/image_formation.csv``: how each synthetic frame was formed (exposure, gain,
image motion during the exposure). The simulator writes it (sim/imaging.py); readers of a
sequence (the emulator's blur-dependent errors) read it here, so they need not import the
simulator.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ffinit_core.errors import DataError

#: Columns of mav0/cam0/image_formation.csv (one row per frame, in frame order).
RECORD_HEADER = (
    "#timestamp [ns],exposure [ns],gain [],blur_px,blur_p95_px,renders,samples,metered_dn"
)
RECORD_FILE = "image_formation.csv"


def read_records(mav0: Path | str) -> dict[str, np.ndarray] | None:
    """mav0/cam0/image_formation.csv as arrays (t_ns int64, exposure_s, gain, blur_px,
    blur_p95_px), or None when the sequence has none (rendered without image formation,
    or real data)."""
    path = Path(mav0) / "cam0" / RECORD_FILE
    if not path.is_file():
        return None
    rows = [ln.split(",") for ln in path.read_text().splitlines() if ln and ln[0] != "#"]
    try:
        t_ns = np.array([int(r[0]) for r in rows], dtype=np.int64)
        vals = np.array([[float(v) for v in r[1:5]] for r in rows], dtype=np.float64)
        vals = vals.reshape(-1, 4)
    except (ValueError, IndexError):
        raise DataError(path, None, f"rows of {RECORD_HEADER[1:]}") from None
    return {
        "t_ns": t_ns,
        "exposure_s": vals[:, 0] * 1e-9,
        "gain": vals[:, 1],
        "blur_px": vals[:, 2],
        "blur_p95_px": vals[:, 3],
    }
