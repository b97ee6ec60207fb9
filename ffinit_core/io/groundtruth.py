"""Ground-truth trajectories: EuRoC 17-column state files and TUM-VI 8-column mocap files."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ffinit_core.errors import DataError
from ffinit_core.io.csvtable import read_csv_table
from ffinit_core.types import GroundTruth


def wxyz_to_xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    """File order (w first, EuRoC / TUM-VI) to the internal scipy order (x, y, z, w)."""
    return np.concatenate([q_wxyz[:, 1:4], q_wxyz[:, :1]], axis=1)


def read_groundtruth_csv(path: Path | str) -> GroundTruth:
    """IMU trajectory in G from a ground-truth CSV.

    17 columns (EuRoC ``state_groundtruth_estimate0``, synthetic): t, p(3), q(w,x,y,z), v(3),
    b_g(3), b_a(3). 8 columns (TUM-VI ``mocap0`` / OpenVINS gt): t, p(3), q(w,x,y,z); the
    velocity then comes from a spline derivative.
    """
    table = read_csv_table(path, (8, 17), "ground truth: t, p xyz, q wxyz[, v, b_g, b_a]")
    vals = table.values
    q = vals[:, 3:7]
    norms = np.linalg.norm(q, axis=1)
    bad = np.nonzero(np.abs(norms - 1.0) > 1e-2)[0]
    if bad.size:
        i = int(bad[0])
        raise DataError(
            table.path,
            int(table.lines[i]),
            "a unit quaternion (w, x, y, z)",
            f"norm {norms[i]:.4g}",
        )
    q_xyzw = wxyz_to_xyzw(q / norms[:, None])
    if vals.shape[1] == 16:
        return GroundTruth(
            table.t_ns,
            vals[:, 0:3].copy(),
            q_xyzw,
            vals[:, 7:10].copy(),
            vals[:, 10:13].copy(),
            vals[:, 13:16].copy(),
        )
    return GroundTruth(table.t_ns, vals[:, 0:3].copy(), q_xyzw)
