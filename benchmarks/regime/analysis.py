"""The map's numbers: per point, group and method the metrics with a bootstrap interval over
segments; per sweep the crossover where FF and the best baseline swap; the levels at which
a metric reaches a paper's value (a reading of the map, never a default).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from reproduce.statistics import bootstrap_interval, bootstrap_means

#: The paper's own methods (FF, SC); every other registered method is a baseline.
OURS = ("ff", "sc")
LEVEL = 0.9  # the intervals' coverage
N_BOOT = 1000


def _abs_if_ok(name: str) -> Callable[[Any], float]:
    def value(s: Any) -> float:
        v = getattr(s, name, None)
        return abs(float(v)) if s.success and v is not None else np.nan

    return value


def _tracked(s: Any) -> float:
    f = getattr(s, "success_tracked", None)
    return np.nan if f is None else 100.0 * bool(f)


#: metric -> (a segment's value: NaN where it does not count, higher is better, label). A
#: metric is the mean of its segments' values (errors and T_tot: over the initialized ones).
METRICS: dict[str, tuple[Callable[[Any], float], bool, str]] = {
    "sr_init": (lambda s: 100.0 * bool(s.success), True, "SR_init (%)"),
    "sr": (_tracked, True, "SR (%)"),
    "T_tot": (_abs_if_ok("T_tot_s"), False, "T_tot (s)"),
    "grav_lin": (_abs_if_ok("gravity_deg_linear"), False, "gravity lin (°)"),
    "grav_ref": (_abs_if_ok("gravity_deg_refined"), False, "gravity ref (°)"),
    "vel_lin": (_abs_if_ok("velocity_mps_linear"), False, "velocity lin (m/s)"),
    "vel_ref": (_abs_if_ok("velocity_mps_refined"), False, "velocity ref (m/s)"),
    "scale_lin": (_abs_if_ok("scale_pct_linear"), False, "scale lin (%)"),
    "scale_ref": (_abs_if_ok("scale_pct_refined"), False, "scale ref (%)"),
}


def values(segs: Sequence[Any], metric: str) -> np.ndarray:
    """The metric's value of every segment (NaN where it does not count)."""
    fn = METRICS[metric][0]
    return np.array([fn(s) for s in segs], dtype=float)


def mean(segs: Sequence[Any], metric: str) -> float | None:
    """The metric over segments (None when no segment counts; SR when one was untracked)."""
    v = values(segs, metric)
    if metric == "sr" and (v.size == 0 or np.isnan(v).any()):
        return None
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else None


@dataclass(frozen=True)
class Cell:
    value: float | None
    interval: tuple[float, float] | None
    n: int  # segments


def cell(segs: Sequence[Any], metric: str, seed: int = 0) -> Cell:
    """A metric of one method's segments with its bootstrap interval over the segments."""
    value = mean(segs, metric)
    iv = None if value is None else bootstrap_interval(values(segs, metric), LEVEL, N_BOOT, seed)
    return Cell(value, iv, len(segs))


def success_metric(by_method: Mapping[str, Sequence[Any]]) -> str:
    """"sr" when every segment was tracked, else "sr_init"."""
    segs = [s for v in by_method.values() for s in v]
    tracked = segs and all(getattr(s, "success_tracked", None) is not None for s in segs)
    return "sr" if tracked else "sr_init"


# ------------------------------------------------------------------------- crossovers
def _axis(x: Sequence[float], log: bool) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    return np.log(x) if log and np.all(x > 0) else x


def zero_crossings(x: Sequence[float], d: Sequence[float | None], log: bool = False) -> list[float]:
    """The levels where d (FF minus the best baseline, per level) changes sign, linearly
    interpolated between neighbouring levels (on a log axis with ``log``); a level where d
    is exactly 0 between a positive and a negative one is that level. None entries skipped."""
    pts = [(xi, float(di)) for xi, di in zip(x, d, strict=True) if di is not None]
    if len(pts) < 2:
        return []
    xs = [p[0] for p in pts]
    ax = _axis(xs, log)
    ds = np.array([p[1] for p in pts])
    out = []
    for i in range(len(pts) - 1):
        a, b = ds[i], ds[i + 1]
        if a == 0.0 and i > 0 and ds[i - 1] * b < 0:
            out.append(float(xs[i]))
        elif a * b < 0:
            t = ax[i] + (ax[i + 1] - ax[i]) * a / (a - b)
            out.append(float(np.exp(t)) if log and np.all(np.asarray(xs) > 0) else float(t))
    return out


def _advantage(ff: Any, base: list, higher: bool) -> Any:
    """FF minus the best baseline, > 0 when FF is better (arrays: per replicate)."""
    best = np.fmax.reduce(base) if higher else np.fmin.reduce(base)
    return ff - best if higher else best - ff


def advantage(by_method: Mapping[str, Sequence[Any]], metric: str) -> float | None:
    """FF's metric minus the best baseline's, signed so that > 0 means FF is better."""
    higher = METRICS[metric][1]
    ff = mean(by_method.get("ff", ()), metric)
    base = [mean(v, metric) for m, v in by_method.items() if m not in OURS]
    base = [b for b in base if b is not None]
    if ff is None or not base:
        return None
    return float(_advantage(ff, base, higher))


def _paired(by_method: Mapping[str, Sequence[Any]]) -> tuple[list, dict]:
    """The segment keys (sequence, segment) every method has, and per method key -> row."""
    rows = {m: {(s.seq, s.segment): s for s in v} for m, v in by_method.items()}
    keys = sorted(set.intersection(*(set(r) for r in rows.values()))) if rows else []
    return keys, rows


@dataclass(frozen=True)
class Crossover:
    levels: list[float]  # on the full data
    interval: tuple[float, float] | None  # of the first crossing, over the replicates
    share: float  # of the bootstrap replicates that have a crossing


def _replicate_advantage(by_method: Mapping[str, Sequence[Any]], metric: str, n_boot: int,
                         rng: np.random.Generator) -> np.ndarray:  # fmt: skip
    """FF's advantage in each of n_boot paired resamplings of the segments (NaN: none)."""
    keys, rows = _paired(by_method)
    if not keys or "ff" not in rows:
        return np.full(n_boot, np.nan)
    idx = rng.integers(0, len(keys), size=(n_boot, len(keys)))

    def reps(m: str) -> np.ndarray:
        return bootstrap_means(values([rows[m][k] for k in keys], metric), idx=idx)

    base = [reps(m) for m in rows if m not in OURS]
    if not base:
        return np.full(n_boot, np.nan)
    return _advantage(reps("ff"), base, METRICS[metric][1])


def crossover(
    x: Sequence[float],
    per_level: Sequence[Mapping[str, Sequence[Any]]],
    metric: str,
    log: bool = False,
    n_boot: int = N_BOOT,
    seed: int = 0,
) -> Crossover:
    """Where FF and the best baseline swap along the levels x (``per_level[i]``: method ->
    segments at level i), with a bootstrap interval: each replicate resamples every level's
    segments (paired: the same segments for every method) and finds its first crossing."""
    found = zero_crossings(x, [advantage(b, metric) for b in per_level], log)
    rng = np.random.default_rng(seed)
    adv = np.array([_replicate_advantage(b, metric, n_boot, rng) for b in per_level])
    firsts = []
    for r in range(n_boot):
        got = zero_crossings(x, [None if np.isnan(v) else float(v) for v in adv[:, r]], log)
        if got:
            firsts.append(got[0])
    a = 100.0 * (1.0 - LEVEL) / 2.0
    iv = (tuple(float(v) for v in np.percentile(firsts, [a, 100.0 - a]))
          if firsts else None)  # fmt: skip
    return Crossover(found, iv, len(firsts) / n_boot if n_boot else 0.0)


def winner(by_method: Mapping[str, Sequence[Any]], metric: str) -> str | None:
    """The method with the best success metric (ties: the shorter T_tot, then the name)."""
    scored = [(mean(v, metric), -(mean(v, "T_tot") or np.inf), m) for m, v in by_method.items()]
    scored = [s for s in scored if s[0] is not None]
    if not scored:
        return None
    return min(scored, key=lambda s: (-s[0], -s[1], s[2]))[2]


def level_reaching(x: Sequence[float], y: Sequence[float | None], target: float,
                   log: bool = False) -> list[float]:  # fmt: skip
    """The levels (interpolated) where the curve y(x) passes target."""
    return zero_crossings(x, [None if v is None else v - target for v in y], log)
