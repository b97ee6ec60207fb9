"""Statistics of a run's segments and attempts: the pooled Stats behind every cell of ours,
the order of methods, and what failed attempts were."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np


class InitOnly(float):
    """An SR that is SR_init (the run did not track): printed with a ° mark."""


@dataclass
class Stats:
    """Pooled over the segments of some sequences (means over the initialized ones)."""

    segments: int
    initialized: int
    tracked: int | None  # the paper's success; None when the run did not track
    T_tot: float | None
    grav_lin: float | None
    vel_lin: float | None
    scale_lin: float | None
    scale_nl: float | None
    win_ate: tuple[float | None, float | None]  # (deg, m)
    traj_ate: tuple[float | None, float | None]

    @property
    def sr_init(self) -> float | None:
        return 100.0 * self.initialized / self.segments if self.segments else None

    @property
    def sr(self) -> float | None:
        """The paper's SR when tracked, else SR_init."""
        if self.tracked is None:
            return None if self.sr_init is None else InitOnly(self.sr_init)
        return 100.0 * self.tracked / self.segments if self.segments else None


#: Track outcomes whose VIO ran to the end of the segment (ok, or over the ATE bound).
TRACK_RAN = ("ok", "track.ate")


def _mean(values: Iterable[Any]) -> float | None:
    v = [abs(float(x)) for x in values if x is not None]
    return float(np.mean(v)) if v else None


def stats(segs: list[Any]) -> Stats:
    """Stats of SegmentOutcome rows (tracking fields read when the evaluation has them)."""
    ok = [s for s in segs if s.success]
    flags = [getattr(s, "success_tracked", None) for s in segs]
    tracked = None if not segs or any(f is None for f in flags) else sum(bool(f) for f in flags)

    def g(name: str) -> float | None:
        return _mean(getattr(s, name, None) for s in ok)

    # ATEs as the evaluation's summary: over the tracks that ran to the segment's end
    ran = [s for s in ok if getattr(s, "track", "") in TRACK_RAN]

    def a(name: str) -> float | None:
        return _mean(getattr(s, name, None) for s in ran)

    return Stats(
        segments=len(segs),
        initialized=len(ok),
        tracked=tracked,
        T_tot=_mean(s.T_tot_s for s in ok),
        grav_lin=g("gravity_deg_linear"),
        vel_lin=g("velocity_mps_linear"),
        scale_lin=g("scale_pct_linear"),
        scale_nl=g("scale_pct_refined"),
        win_ate=(a("win_ate_deg"), a("win_ate_m")),
        traj_ate=(a("traj_ate_deg"), a("traj_ate_m")),
    )


def order_pairs(values: dict[str, float | None], higher_better: bool) -> dict:
    """(a, b) -> +1 when a is better than b, -1 worse, 0 tied (None values left out)."""
    out = {}
    keys = [k for k, v in values.items() if v is not None]
    for i, a in enumerate(keys):
        for b in keys[i + 1 :]:
            d = values[a] - values[b]
            s = 0 if abs(d) < 1e-9 else (1 if d > 0 else -1)
            out[(a, b)] = s if higher_better else -s
    return out


def failure_digest(atts: list[Any], segs: list[Any], top: int = 3, example: bool = True) -> str:
    """What a method's failed attempts were (measured): counts per reason, one message."""
    failed = [a for a in atts if not a.success]
    first_ok = sum(1 for s in segs if s.success and s.attempts == 1)
    text = f"{len(atts)} attempts, first attempt initialized {first_ok}/{len(segs)} segments"
    if failed:
        reasons = Counter(a.reason for a in failed).most_common(top)
        msg = next((a.message for a in failed if a.reason == reasons[0][0] and a.message), "")
        text += "; failed: " + ", ".join(f"{r} ×{n}" for r, n in reasons)
        if example and msg:
            text += f" (e.g. “{msg[:90]}”)"
    tracks = Counter(getattr(s, "track", "") for s in segs if s.success)
    bad = {k: v for k, v in tracks.items() if k and k != "ok"}
    if bad:
        text += "; tracking: " + ", ".join(f"{k} ×{v}" for k, v in sorted(bad.items()))
    return text



def bootstrap_interval(
    values: Any, level: float = 0.9, n_boot: int = 2000, seed: int = 0
) -> tuple[float, float] | None:
    """Percentile bootstrap interval of the mean of ``values`` over the rows (NaN rows are
    resampled but left out of a replicate's mean: "the mean over the initialized
    segments"): rows drawn with replacement ``n_boot`` times, a replicate without a finite
    row left out; (lower, upper) at ``level`` (0.9: the 5th and 95th percentiles), or None
    with no finite replicate."""
    reps = bootstrap_means(values, n_boot, seed)
    reps = reps[np.isfinite(reps)]
    if reps.size == 0:
        return None
    a = 100.0 * (1.0 - level) / 2.0
    lo, hi = np.percentile(reps, [a, 100.0 - a])
    return float(lo), float(hi)


def bootstrap_means(values: Any, n_boot: int = 2000, seed: int = 0,
                    idx: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """The means (NaN rows left out; NaN where a replicate has no finite row) of ``n_boot``
    resamplings of values' rows, or of the given index rows ``idx`` [n_boot, n]."""
    v = np.asarray(values, dtype=float).ravel()
    if v.size == 0:
        return np.full(n_boot if idx is None else len(idx), np.nan)
    if idx is None:
        idx = np.random.default_rng(seed).integers(0, v.size, size=(n_boot, v.size))
    x = v[idx]
    ok = np.isfinite(x)
    n = ok.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, np.where(ok, x, 0.0).sum(axis=1) / n, np.nan)
