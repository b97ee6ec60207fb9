"""Paper-style figures (PNG) from the protocol's rows, with matplotlib's Agg canvas.

Figure objects are built without pyplot (no global state, no display); each PNG is written
atomically and without a timestamp, so the same rows give the same bytes.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ffinit_core.eval.protocol import (
    FAIL_CATEGORIES,
    TRACK_OK,
    AttemptRecord,
    SegmentOutcome,
)
from ffinit_core.io.atomic import atomic_path
from ffinit_core.methods import label as method_label

CATEGORY_COLORS = {
    "obs": "#4c72b0",
    "lin": "#dd8452",
    "nl": "#55a868",
    "cov": "#c44e52",
    "error": "#8c8c8c",
}
CATEGORY_LABELS = {"obs": "Obs.", "lin": "Lin.", "nl": "NL.", "cov": "Cov.", "error": "error"}


def _label(m: str) -> str:
    return method_label(m)


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=110, metadata={"Software": None})
    return path


def _empty(ax, text: str = "no data") -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="0.4")


def failure_sources(attempts: list[AttemptRecord], methods: list[str], path: Path) -> Path:
    """Stacked bars of failed attempts per category (Obs. / Lin. / NL. / Cov.) per method."""
    fig = Figure(figsize=(1.6 + 1.3 * len(methods), 3.6), layout="constrained")
    ax = fig.add_subplot()
    counts = {
        m: Counter(a.category for a in attempts if a.method == m and not a.success) for m in methods
    }
    x = np.arange(len(methods))
    bottom = np.zeros(len(methods))
    for cat in FAIL_CATEGORIES:
        h = np.array([counts[m].get(cat, 0) for m in methods], dtype=float)
        if cat == "error" and not h.any():
            continue
        ax.bar(x, h, 0.6, bottom=bottom, color=CATEGORY_COLORS[cat], label=CATEGORY_LABELS[cat])
        bottom += h
    ax.set_xticks(x, [_label(m) for m in methods])
    ax.set_ylabel("failed attempts")
    ax.set_title("Failure sources")
    ax.legend(fontsize=8)
    if not bottom.any():
        _empty(ax, "no failed attempts")
    return _save(fig, path)


#: Colours of the explanation's cause columns (eval/causes.py)
CAUSE_COLORS = {
    "model": "#4c72b0",
    "biases": "#dd8452",
    "noise": "#e6b35a",
    "samples": "#55a868",
    "ransac": "#8172b3",
    "motion": "#64b5cd",
    "two causes": "#937860",
    "unexplained": "#c44e52",
    "not attributable": "#bbbbbb",
}


def failure_causes(rows: list[dict], methods: list[str], path: Path) -> Path:
    """The explained failed attempts per method: by check category (left, the paper's
    failure sources) and by cause (right, eval/causes.py), stacked bars."""
    from ffinit_core.eval.causes import cause_column

    fig = Figure(figsize=(2.4 + 2.2 * len(methods), 3.8), layout="constrained")
    ax_check, ax_cause = fig.subplots(1, 2, sharey=True)
    x = np.arange(len(methods))
    panels = (
        (ax_check, "Failures by check", FAIL_CATEGORIES, CATEGORY_COLORS, CATEGORY_LABELS,
         lambda r: r["original"]["category"]),
        (ax_cause, "Failures by cause", tuple(CAUSE_COLORS), CAUSE_COLORS, {},
         lambda r: cause_column(r["cause"])),
    )  # fmt: skip
    for ax, title, keys, colors, labels, key_of in panels:
        counts = {m: Counter(key_of(r) for r in rows if r["method"] == m) for m in methods}
        bottom = np.zeros(len(methods))
        for k in keys:
            h = np.array([counts[m].get(k, 0) for m in methods], dtype=float)
            if not h.any():
                continue
            ax.bar(x, h, 0.6, bottom=bottom, color=colors[k], label=labels.get(k, k))
            bottom += h
        ax.set_xticks(x, [_label(m) for m in methods])
        ax.set_title(title)
        if bottom.any():
            ax.legend(fontsize=7)
        else:
            _empty(ax, "no failed attempts")
    ax_check.set_ylabel("failed attempts (explained)")
    return _save(fig, path)


def t_tot_distribution(segments: list[SegmentOutcome], methods: list[str], path: Path) -> Path:
    """T_tot of the initialized segments per method (box + points), SR in the labels."""
    fig = Figure(figsize=(1.6 + 1.3 * len(methods), 3.6), layout="constrained")
    ax = fig.add_subplot()
    data, labels = [], []
    for m in methods:
        segs = [s for s in segments if s.method == m]
        T = [s.T_tot_s for s in segs if s.success and s.T_tot_s is not None]
        data.append(T)
        sr = 100.0 * len(T) / len(segs) if segs else 0.0
        labels.append(f"{_label(m)}\nSR {sr:.0f}%")
    pos = np.arange(1, len(methods) + 1)
    keep = [i for i, d in enumerate(data) if d]
    if keep:
        ax.boxplot([data[i] for i in keep], positions=pos[keep], widths=0.5, showfliers=False)
        for i in keep:
            jitter = np.linspace(-0.12, 0.12, len(data[i])) if len(data[i]) > 1 else [0.0]
            ax.plot(pos[i] + np.asarray(jitter), data[i], ".", color="#4c72b0", alpha=0.6)
    else:
        _empty(ax, "no initialized segment")
    ax.set_xticks(pos, labels)
    ax.set_xlim(0.4, len(methods) + 0.6)
    ax.set_ylabel("T_tot (s)")
    ax.set_title("Data used until success (T_tot)")
    return _save(fig, path)


ERROR_PANELS = (
    ("gravity", "gravity_deg", "gravity error (°)"),
    ("velocity", "velocity_mps", "velocity error (m/s)"),
    ("scale", "scale_pct", "scale error (%)"),
)


def error_boxplots(segments: list[SegmentOutcome], methods: list[str], path: Path) -> Path:
    """Errors of the successful attempts: linear and refined boxes per method, one panel each."""
    fig = Figure(figsize=(4.0 * len(ERROR_PANELS), 3.6), layout="constrained")
    axes = fig.subplots(1, len(ERROR_PANELS))
    ok = [s for s in segments if s.success]
    for ax, (_, key, title) in zip(axes, ERROR_PANELS, strict=True):
        any_data = False
        for j, m in enumerate(methods):
            for k, (stage, color) in enumerate((("linear", "#dd8452"), ("refined", "#4c72b0"))):
                v = [
                    abs(getattr(s, f"{key}_{stage}"))
                    for s in ok
                    if s.method == m and getattr(s, f"{key}_{stage}") is not None
                ]
                if not v:
                    continue
                any_data = True
                b = ax.boxplot(
                    [v], positions=[j + 1 + (k - 0.5) * 0.35], widths=0.3, patch_artist=True
                )
                for patch in b["boxes"]:
                    patch.set_facecolor(color)
        ax.set_xticks(np.arange(1, len(methods) + 1), [_label(m) for m in methods])
        ax.set_xlim(0.4, len(methods) + 0.6)
        ax.set_title(title)
        if not any_data:
            _empty(ax)
    axes[0].plot([], [], "s", color="#dd8452", label="linear")
    axes[0].plot([], [], "s", color="#4c72b0", label="refined")
    axes[0].legend(fontsize=8)
    return _save(fig, path)


def attempt_runtime(attempts: list[AttemptRecord], methods: list[str], path: Path) -> Path:
    """Mean per-attempt runtime per method, stacked by pipeline stage (the paper's breakdown)."""
    fig = Figure(figsize=(2.4 + 1.4 * len(methods), 3.8), layout="constrained")
    ax = fig.add_subplot()
    stage_sum: dict[str, dict[str, float]] = {m: defaultdict(float) for m in methods}
    n = Counter()
    for a in attempts:
        if a.method not in stage_sum:
            continue
        n[a.method] += 1
        for k, v in a.timing_ms.items():
            stage_sum[a.method][k] += float(v)
        # time outside the named stages (or all of it, when the attempt had no breakdown)
        rest = (a.time_ms or 0.0) - sum(a.timing_ms.values())
        if rest > 1e-6:
            stage_sum[a.method]["other"] += rest
    stages = sorted({k for m in methods for k in stage_sum[m]})
    x = np.arange(len(methods))
    bottom = np.zeros(len(methods))
    cmap = __import__("matplotlib").colormaps["tab20"]
    for i, st in enumerate(stages):
        h = np.array([stage_sum[m][st] / n[m] if n[m] else 0.0 for m in methods])
        ax.bar(x, h, 0.6, bottom=bottom, color=cmap(i % 20), label=st)
        bottom += h
    ax.set_xticks(x, [_label(m) for m in methods])
    ax.set_ylabel("mean time per attempt (ms)")
    ax.set_title("Per-attempt runtime")
    if stages:
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    else:
        _empty(ax)
    return _save(fig, path)


def traj_ate(
    segments: list[SegmentOutcome], methods: list[str], path: Path, bound_m: float = 0.5
) -> Path:
    """Traj. ATE of every initialized segment per method (log scale), a box over the tracks
    that ran to the end, the success bound dashed; tracks stopped by track.diverged /
    track.lost / track.error are counted above the axes (their ATE is not scored)."""
    fig = Figure(figsize=(2.4 + 1.4 * len(methods), 3.8), layout="constrained")
    ax = fig.add_subplot()
    ok = [s for s in segments if s.success]
    any_data = False
    for j, m in enumerate(methods):
        mine = [s for s in ok if s.method == m]
        ran = [s.traj_ate_m for s in mine
               if s.traj_ate_m is not None and s.track in (TRACK_OK, "track.ate")]  # fmt: skip
        stopped = sum(1 for s in mine if s.track not in (TRACK_OK, "track.ate", ""))
        if ran:
            any_data = True
            ax.boxplot([ran], positions=[j + 1], widths=0.5, showfliers=False)
            jitter = np.linspace(-0.12, 0.12, len(ran)) if len(ran) > 1 else [0.0]
            ax.plot(j + 1 + np.asarray(jitter), ran, "o", color="#4c72b0", ms=4, alpha=0.8)
        if stopped:
            ax.annotate(f"{stopped} stopped", (j + 1, 1.0), xycoords=("data", "axes fraction"),
                        ha="center", va="bottom", fontsize=8, color="#c44e52")  # fmt: skip
    ax.axhline(bound_m, color="#c44e52", ls="--", lw=1, label=f"SR bound {bound_m:g} m")
    ax.set_yscale("log")
    ax.set_xticks(np.arange(1, len(methods) + 1), [_label(m) for m in methods])
    ax.set_xlim(0.4, len(methods) + 0.6)
    ax.set_ylabel("Traj. ATE (m)")
    ax.set_title("Tracking from the initialization", pad=14)
    ax.legend(fontsize=8)
    if not any_data:
        _empty(ax)
    return _save(fig, path)


def write_figures(
    out_dir: Path,
    segments: list[SegmentOutcome],
    attempts: list[AttemptRecord],
    methods: list[str],
    bound_m: float = 0.5,
) -> list[Path]:
    """The four protocol figures in out_dir/figures/, and Traj. ATE when the run tracked."""
    d = Path(out_dir) / "figures"
    out = [
        failure_sources(attempts, methods, d / "failure_sources.png"),
        t_tot_distribution(segments, methods, d / "t_tot.png"),
        error_boxplots(segments, methods, d / "errors.png"),
        attempt_runtime(attempts, methods, d / "runtime.png"),
    ]
    if any(s.success_tracked is not None for s in segments):
        out.append(traj_ate(segments, methods, d / "traj_ate.png", bound_m))
    return out


def sweep_plot(param: str, values: list[str], rows: dict, methods: list[str], path: Path) -> Path:
    """SR, mean T_tot and refined gravity error against the swept value, one line per method.

    rows[(value, method)] is a report.MethodSummary.
    """
    fig = Figure(figsize=(11, 3.4), layout="constrained")
    axes = fig.subplots(1, 3)
    x = np.arange(len(values))
    tracked = any(r.sr_track_pct is not None for r in rows.values())
    panels = (
        ("SR (%), dashed: SR_init" if tracked else "SR_init (%)",
         (lambda r: r.sr_track_pct) if tracked else (lambda r: r.sr_pct)),
        ("mean T_tot (s)", lambda r: r.T_tot_mean_s),
        ("gravity error refined (°)", lambda r: r.gravity_deg[1]),
    )  # fmt: skip

    def line(ax: Any, m: str, get: Any, style: str, **kw: Any) -> Any:
        y = [get(rows[(v, m)]) if (v, m) in rows else None for v in values]
        y = np.array([np.nan if q is None else q for q in y], dtype=float)
        return ax.plot(x, y, style, **kw)[0]

    for k, (ax, (title, get)) in enumerate(zip(axes, panels, strict=True)):
        for m in methods:
            h = line(ax, m, get, "o-", label=_label(m))
            if k == 0 and tracked:
                line(ax, m, lambda r: r.sr_pct, "--", color=h.get_color(), alpha=0.6)
        ax.set_xticks(x, values)
        ax.set_xlabel(param)
        ax.set_title(title)
    axes[0].set_ylim(0, 105)  # SR on its full scale: a flat 100 % must look flat
    axes[0].legend(fontsize=8)
    return _save(fig, path)


def nees_figure(attempts: list[AttemptRecord], methods: list[str], path: Path) -> Path:
    """Per block, every successful attempt's NEES / dof by method (log scale): 1 is
    consistent; the dotted line is OpenVINS's fixed variance factor for the block."""
    from ffinit_core.eval.consistency import BLOCKS, COLUMN, DOF, OPENVINS_FACTOR

    fig = Figure(figsize=(12, 3.4), layout="constrained")
    axes = fig.subplots(1, len(BLOCKS))
    rng = np.random.default_rng(0)  # horizontal jitter of the points only
    for ax, b in zip(axes, BLOCKS, strict=True):
        shown = False
        for i, m in enumerate(methods):
            y = np.array([getattr(a, COLUMN[b]) for a in attempts if a.method == m and a.success
                          and getattr(a, COLUMN[b]) is not None], float) / DOF[b]  # fmt: skip
            y = y[np.isfinite(y) & (y > 0)]
            if y.size:
                ax.plot(i + rng.uniform(-0.15, 0.15, y.size), y, "o", ms=3, alpha=0.6)
                ax.plot([i - 0.3, i + 0.3], [y.mean()] * 2, "k-", lw=2)
                shown = True
        if not shown:
            _empty(ax)
            continue
        ax.set_yscale("log")
        ax.axhline(1.0, color="0.3", lw=1)
        ax.axhline(OPENVINS_FACTOR[b], color="0.3", lw=1, ls=":")
        ax.set_xticks(range(len(methods)), [_label(m) for m in methods], rotation=30, fontsize=8)
        ax.set_title(f"{b}: NEES / dof (bar: mean)", fontsize=9)
    axes[0].set_ylabel("NEES / dof (1: consistent; dotted: OpenVINS's factor)", fontsize=8)
    return _save(fig, path)
