"""The tracker's failure categories (issue 12), as ``Failure`` records of category ``track``.

- ``track.diverged``: a state is not finite, the speed or a bias is beyond physical bounds,
  or the solver threw (an indeterminant system: the graph lost its constraints);
- ``track.lost``: fewer than track_lost_tracks KLT tracks for track_lost_frames frames in a
  row;
- ``track.ate``: Traj. ATE at or above track_ate_bound (decided against the truth after
  tracking: ``evaluate``).
"""

from __future__ import annotations

import numpy as np

from ffinit_core.init.records import Failure
from ffinit_core.options import TrackOptions

DIVERGED = "track.diverged"
LOST = "track.lost"
ATE = "track.ate"
ERROR = "track.error"  # an exception outside the solver (a bug or bad data), not a category
REASONS = (DIVERGED, LOST, ATE)


def diverged(
    p: np.ndarray, v: np.ndarray, b_g: np.ndarray, b_a: np.ndarray, opts: TrackOptions
) -> Failure | None:
    """track.diverged when a state is not physical, else None."""
    x = np.concatenate([np.ravel(p), np.ravel(v), np.ravel(b_g), np.ravel(b_a)])
    if not np.all(np.isfinite(x)):
        return Failure("track", DIVERGED, "the state is not finite")
    checks = (
        ("speed", np.linalg.norm(v), opts.max_speed_mps, "m/s"),
        ("|b_g|", np.linalg.norm(b_g), opts.max_bg_radps, "rad/s"),
        ("|b_a|", np.linalg.norm(b_a), opts.max_ba_mps2, "m/s^2"),
    )
    for name, value, bound, unit in checks:
        if value > bound:
            msg = f"{name} {value:.3g} {unit} > {bound:g} {unit}"
            return Failure("track", DIVERGED, msg, float(value), float(bound))
    return None


def solver_failure(exc: Exception) -> Failure:
    """track.diverged from a gtsam exception, in one line: its first line and the variable it
    names (e.g. 'solver: Indeterminant linear system ... (Symbol: x64)')."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    head = lines[0].rstrip(".:") if lines else type(exc).__name__
    sym = next((ln[ln.find("(Symbol") :].rstrip(".") for ln in lines if "(Symbol" in ln), "")
    return Failure("track", DIVERGED, f"solver: {head} {sym}".strip())


class LostMonitor:
    """Counts consecutive frames with fewer than min_tracks tracks."""

    def __init__(self, min_tracks: int, frames: int):
        self.min_tracks, self.frames, self.run = int(min_tracks), int(frames), 0

    def update(self, num_tracks: int) -> Failure | None:
        self.run = self.run + 1 if num_tracks < self.min_tracks else 0
        if self.run >= self.frames:
            msg = f"{num_tracks} tracks < {self.min_tracks} for {self.run} frames"
            return Failure("track", LOST, msg, float(num_tracks), float(self.min_tracks))
        return None


def ate_failure(traj_ate_m: float | None, bound_m: float) -> Failure | None:
    """track.ate when Traj. ATE is at or above the bound (or not finite), else None."""
    if traj_ate_m is None or not np.isfinite(traj_ate_m) or traj_ate_m >= bound_m:
        shown = "nan" if traj_ate_m is None else f"{traj_ate_m:.3g}"
        value = None if traj_ate_m is None or not np.isfinite(traj_ate_m) else float(traj_ate_m)
        return Failure("track", ATE, f"Traj. ATE {shown} m >= {bound_m:g} m", value, bound_m)
    return None
