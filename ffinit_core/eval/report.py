"""Paper-style tables from the protocol's rows: summary.md, segments.csv, sweep tables.

Per method: SR_init (%) = initialized segments / segments; SR (%), the paper's = segments
initialized *and* tracked to their end under the ATE bound / segments (when the run tracked,
DESIGN §7); T_tot mean and median over the initialized segments; Win. ATE and Traj. ATE;
errors of the successful attempts (mean of |error|), linear and refined; mean attempt time
over every attempt. Pure functions of the rows, so a resumed run gives byte-identical tables.
"""

from __future__ import annotations

import csv
import io
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ffinit_core.eval.protocol import FAIL_CATEGORIES, TRACK_OK, AttemptRecord, SegmentOutcome
from ffinit_core.io.atomic import write_text_atomic
from ffinit_core.methods import label as method_label

CRITERION = (
    "Success criterion: initialization-only (the attempt passes every check of the "
    "initializer: linear, refinement converged, covariance recovered). The paper also "
    "requires the tracked VIO trajectory to stay under 0.5 m ATE over the segment, which "
    "this criterion omits."
)
CRITERION_TRACKED = (
    "Success criteria: SR is the paper's (the initialization converged, its covariance was "
    "recovered, and the VIO started from it tracked the rest of the segment with a Traj. ATE "
    "below {bound}, neither diverging nor losing its tracks); SR_init counts the "
    "initialization alone. Win. ATE: the init window's keyframes; Traj. ATE: the window's "
    "keyframes and the tracked frames to the segment's end; position RMSE after a 4-DoF "
    "(yaw + translation) alignment, no scale; means over the initialized segments (Traj. ATE: "
    "those whose track ran to the end)."
)


@dataclass
class MethodSummary:
    """One row of the paper-style table (sr_pct: SR_init, the initialization alone)."""

    method: str
    segments: int
    successes: int
    attempts: int
    sr_pct: float
    T_tot_mean_s: float | None
    T_tot_median_s: float | None
    gravity_deg: tuple[float | None, float | None]
    velocity_mps: tuple[float | None, float | None]
    scale_pct: tuple[float | None, float | None]
    attempt_ms: float | None
    failures: dict[str, int]
    sr_track_pct: float | None = None  # the paper's SR (tracked); None: not tracked
    win_ate_m: float | None = None
    traj_ate_m: float | None = None
    tracks: dict[str, int] | None = None  # track outcome -> initialized segments


def _mean_abs(values: Iterable[float | None]) -> float | None:
    v = [abs(x) for x in values if x is not None]
    return float(np.mean(v)) if v else None


def summarize_method(
    method: str, segments: list[SegmentOutcome], attempts: list[AttemptRecord]
) -> MethodSummary:
    segs = [s for s in segments if s.method == method]
    atts = [a for a in attempts if a.method == method]
    ok = [s for s in segs if s.success]
    T = [s.T_tot_s for s in ok if s.T_tot_s is not None]
    times = [a.time_ms for a in atts if a.time_ms is not None]
    fails = Counter(a.category for a in atts if not a.success)
    return MethodSummary(
        method=method,
        segments=len(segs),
        successes=len(ok),
        attempts=len(atts),
        sr_pct=100.0 * len(ok) / len(segs) if segs else 0.0,
        T_tot_mean_s=float(np.mean(T)) if T else None,
        T_tot_median_s=float(np.median(T)) if T else None,
        gravity_deg=(
            _mean_abs(s.gravity_deg_linear for s in ok),
            _mean_abs(s.gravity_deg_refined for s in ok),
        ),
        velocity_mps=(
            _mean_abs(s.velocity_mps_linear for s in ok),
            _mean_abs(s.velocity_mps_refined for s in ok),
        ),
        scale_pct=(
            _mean_abs(s.scale_pct_linear for s in ok),
            _mean_abs(s.scale_pct_refined for s in ok),
        ),
        attempt_ms=float(np.mean(times)) if times else None,
        failures={c: fails.get(c, 0) for c in FAIL_CATEGORIES},
        **_track_summary(segs, ok),
    )


def _track_summary(segs: list[SegmentOutcome], ok: list[SegmentOutcome]) -> dict:
    """SR (paper), Win. ATE, Traj. ATE over a method's segments (module doc, CRITERION_TRACKED)."""
    win = [s.win_ate_m for s in ok if s.win_ate_m is not None]
    out: dict = {"win_ate_m": float(np.mean(win)) if win else None}
    tracked = [s for s in segs if s.success_tracked is not None]
    if not segs or len(tracked) < len(segs):
        return out
    ran = [s.traj_ate_m for s in ok
           if s.traj_ate_m is not None and s.track in (TRACK_OK, "track.ate")]  # fmt: skip
    return out | {
        "sr_track_pct": 100.0 * sum(s.success_tracked for s in segs) / len(segs),
        "traj_ate_m": float(np.mean(ran)) if ran else None,
        "tracks": dict(sorted(Counter(s.track for s in ok).items())),
    }


def _f(x: float | None, fmt: str) -> str:
    return "–" if x is None else format(x, fmt)


def _pair(p: tuple[float | None, float | None], fmt: str) -> str:
    return f"{_f(p[0], fmt)} / {_f(p[1], fmt)}"


def method_table(rows: list[MethodSummary], first: str = "method") -> str:
    """The paper-style markdown table, one row per method (or per swept value): SR_init, SR
    (the paper's, "–" when not tracked), T_tot, errors, Win. ATE, Traj. ATE, attempt time."""
    head = (
        f"| {first} | segments | SR_init (%) | SR (%) | T_tot mean (s) | T_tot median (s) | "
        "gravity lin / ref (°) | velocity lin / ref (m/s) | scale lin / ref (%) | "
        "Win. ATE (m) | Traj. ATE (m) | attempt (ms) |"
    )
    lines = [head, "|" + "---|" * 12]
    for r in rows:
        label = method_label(r.method) if first == "method" else r.method
        lines.append(
            f"| {label} | {r.segments} | {r.sr_pct:.1f} | {_f(r.sr_track_pct, '.1f')} | "
            f"{_f(r.T_tot_mean_s, '.2f')} | "
            f"{_f(r.T_tot_median_s, '.2f')} | {_pair(r.gravity_deg, '.2f')} | "
            f"{_pair(r.velocity_mps, '.3f')} | {_pair(r.scale_pct, '.1f')} | "
            f"{_f(r.win_ate_m, '.3f')} | {_f(r.traj_ate_m, '.3f')} | "
            f"{_f(r.attempt_ms, '.1f')} |"
        )
    return "\n".join(lines)


def track_table(rows: list[MethodSummary]) -> str:
    """Initialized segments per track outcome (ok, track.ate, track.diverged, ...)."""
    kinds = sorted({k for r in rows for k in (r.tracks or {})})
    lines = ["| method | " + " | ".join(kinds) + " |", "|" + "---|" * (len(kinds) + 1)]
    for r in rows:
        cells = " | ".join(str((r.tracks or {}).get(k, 0)) for k in kinds)
        lines.append(f"| {method_label(r.method)} | {cells} |")
    return "\n".join(lines)


def failure_table(rows: list[MethodSummary], attempts: list[AttemptRecord]) -> str:
    """Failed attempts per category (the failure-source figure's numbers) and top reasons."""
    lines = ["| method | attempts | " + " | ".join(FAIL_CATEGORIES) + " | top reasons |"]
    lines.append("|" + "---|" * (len(FAIL_CATEGORIES) + 3))
    for r in rows:
        reasons = Counter(a.reason for a in attempts if a.method == r.method and not a.success)
        top = ", ".join(f"{k} ×{v}" for k, v in sorted(reasons.items(), key=lambda kv: -kv[1])[:3])
        counts = " | ".join(str(r.failures[c]) for c in FAIL_CATEGORIES)
        lines.append(f"| {method_label(r.method)} | {r.attempts} | {counts} | {top or '–'} |")
    return "\n".join(lines)


def criterion_text(rows: list[MethodSummary], bound: str) -> str:
    """The success criterion the rows were scored with (tracked: the paper's, with bound)."""
    tracked = any(r.sr_track_pct is not None for r in rows)
    return CRITERION_TRACKED.format(bound=bound) if tracked else CRITERION


def summary_markdown(
    segments: list[SegmentOutcome],
    attempts: list[AttemptRecord],
    methods: list[str],
    *,
    title: str = "ffinit-eval summary",
    notes: list[str] | None = None,
    ate_bound_m: float = 0.5,
) -> str:
    rows = [summarize_method(m, segments, attempts) for m in methods]
    seqs = list(dict.fromkeys(s.seq for s in segments))
    criterion = criterion_text(rows, f"{ate_bound_m:g} m")
    parts = [
        f"# {title}",
        "",
        f"Sequences: {', '.join(seqs) or '–'}. {criterion}",
        "",
        "Errors are means of |error| over the initialized segments (the successful attempt of "
        "each); T_tot over the initialized segments; attempt time over every attempt.",
        "",
        method_table(rows),
        "",
        "## Failure sources (failed attempts per category)",
        "",
        failure_table(rows, attempts),
    ]
    if any(r.sr_track_pct is not None for r in rows):
        parts += ["", "## Tracking outcomes (initialized segments)", "", track_table(rows)]
    if len(seqs) > 1:
        parts += ["", "## Success rate per sequence (%)", "", _per_seq_table(segments, methods)]
    if notes:
        parts += ["", *notes]
    return "\n".join(parts) + "\n"


def _per_seq_table(segments: list[SegmentOutcome], methods: list[str]) -> str:
    seqs = list(dict.fromkeys(s.seq for s in segments))
    lines = ["| method | " + " | ".join(seqs) + " |", "|" + "---|" * (len(seqs) + 1)]
    for m in methods:
        cells = []
        for q in seqs:
            segs = [s for s in segments if s.method == m and s.seq == q]
            ok = sum(s.success for s in segs)
            cells.append(f"{100.0 * ok / len(segs):.1f}" if segs else "–")
        lines.append(f"| {method_label(m)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def segments_csv(segments: list[SegmentOutcome]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=SegmentOutcome.columns(), lineterminator="\n")
    writer.writeheader()
    for s in segments:
        writer.writerow(s.to_row())
    return buf.getvalue()


def read_segments(path: Path) -> list[SegmentOutcome]:
    with open(path, newline="") as fh:
        return [SegmentOutcome.from_row(r) for r in csv.DictReader(fh)]


def write_tables(
    out_dir: Path,
    segments: list[SegmentOutcome],
    attempts: list[AttemptRecord],
    methods: list[str],
    notes: list[str] | None = None,
    ate_bound_m: float = 0.5,
) -> None:
    """segments.csv and summary.md, each written atomically."""
    write_text_atomic(out_dir / "segments.csv", segments_csv(segments))
    md = summary_markdown(segments, attempts, methods, notes=notes, ate_bound_m=ate_bound_m)
    write_text_atomic(out_dir / "summary.md", md)
