"""Keyframe poses of a successful attempt in TUM format, so ``evo_ape tum gt.tum est.tum -a``
works on them.

``seg007_est.tum`` holds the estimate (refined, else linear) in G with the yaw of I0 and the
origin at I0; ``seg007_gt.tum`` the true keyframe poses relative to I0 when the result carries
its Truth. Both use the keyframe times, so evo associates them exactly; yaw and origin are
arbitrary in both, so align (``-a``) before comparing.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation


def _writer():
    try:
        from ffinit_core.io.trajectory import write_tum
    except ImportError:  # the io module is owned elsewhere; skip rather than duplicate it
        warnings.warn(
            "ffinit_core.io.trajectory.write_tum is not available: TUM poses not written",
            stacklevel=3,
        )
        return None
    return write_tum


def write_attempt_poses(result: Any, folder: Path, segment: int) -> list[Path]:
    """Write the estimated (and true) keyframe poses of one successful attempt."""
    window = getattr(result, "window", None)
    est = getattr(result, "refined", None) or getattr(result, "linear", None)
    if window is None or est is None:
        return []
    write_tum = _writer()
    if write_tum is None:
        return []
    t_ns = np.asarray(window.t_ns, dtype=np.int64)
    written = []
    pairs = [("est", est)]
    truth = getattr(result, "truth", None)
    if truth is not None and getattr(truth, "R_G_Ii", None) is not None:
        pairs.append(("gt", truth))
    for tag, poses in pairs:
        R = np.asarray(poses.R_G_Ii, dtype=float)
        p = np.asarray(poses.p_G_Ii, dtype=float)
        if R.shape[0] != t_ns.shape[0] or p.shape[0] != t_ns.shape[0]:
            continue
        path = Path(folder) / f"seg{segment:03d}_{tag}.tum"
        write_tum(path, t_ns, p, Rotation.from_matrix(R).as_quat())
        written.append(path)
    return written


def write_track_poses(outcome: Any, folder: Path, segment: int) -> list[Path]:
    """The tracked trajectory of one segment (issue 12): ``seg007_track_est.tum``, already
    4-DoF aligned onto the truth, and ``seg007_track_gt.tum``, the truth in the dataset's
    frame, over the rows Traj. ATE is computed on (the init window's keyframes, then every
    tracked frame). ``evo_ape tum seg007_track_gt.tum seg007_track_est.tum`` *without* ``-a``
    reproduces traj_ate_m (evo's -a is a 6-DoF alignment, which would absorb a tilt)."""
    from ffinit_core.track.metrics import apply_alignment

    write_tum = _writer()
    if write_tum is None:
        return []
    p, R = apply_alignment(outcome.R_align, outcome.t_align, outcome.p_est, outcome.R_est)
    ok = np.all(np.isfinite(p), axis=1) & np.all(np.isfinite(R.reshape(len(R), -1)), axis=1)
    t_ns = np.asarray(outcome.t_ns, dtype=np.int64)[ok]
    written = []
    for tag, pos, rot in (("est", p[ok], R[ok]),
                          ("gt", outcome.p_true[ok], outcome.R_true[ok])):  # fmt: skip
        path = Path(folder) / f"seg{segment:03d}_track_{tag}.tum"
        write_tum(path, t_ns, pos, Rotation.from_matrix(rot).as_quat())
        written.append(path)
    return written
