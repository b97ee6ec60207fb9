"""The map's figures (PNG, matplotlib's Agg canvas): per sweep the success rate and T_tot of
every method against the level (the default marked, the crossover shaded), and the 2-D map
coloured by the winning method."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ffinit_core.io.atomic import atomic_path
from ffinit_core.methods import label as method_label
from regime.analysis import METRICS, cell, crossover, success_metric
from regime.document import GROUP_RIG, GROUP_TITLE, MapData, _sweep_points, pair_grid
from regime.levels import PAIR, SWEEP_BY_KEY, default_level
from regime.plan import PAIR_KEY

COLOURS = {"ff": "#d62728", "sc": "#ff7f0e", "dongsi": "#1f77b4", "lc": "#2ca02c",
           "dep_ab": "#9467bd", "dep_const": "#8c564b"}  # fmt: skip


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=80)
    return path


def sweep_figure(data: MapData, key: str, path: Path) -> Path | None:
    sw = SWEEP_BY_KEY[key]
    pts = _sweep_points(data, key)
    groups = [g for g in data.groups if any(data.at(p, g) for p in pts)]
    if not groups:
        return None
    fig = Figure(figsize=(4.2 * len(groups), 6.0))
    for j, g in enumerate(groups):
        have = [(p.levels[0], data.at(p, g)) for p in pts if data.at(p, g)]
        x = np.array([h[0] for h in have])
        metric = success_metric({m: s for _, b in have for m, s in b.items()})
        for i, met in enumerate((metric, "T_tot")):
            ax = fig.add_subplot(2, len(groups), i * len(groups) + j + 1)
            for m in data.methods:
                cs = [cell(b.get(m, []), met) for _, b in have]
                y = np.array([np.nan if c.value is None else c.value for c in cs])
                lo = np.array([np.nan if c.interval is None else c.interval[0] for c in cs])
                hi = np.array([np.nan if c.interval is None else c.interval[1] for c in cs])
                ax.plot(x, y, "o-", color=COLOURS.get(m), label=method_label(m), lw=1.5 if
                        m == "ff" else 1.0, ms=3)  # fmt: skip
                ax.fill_between(x, lo, hi, color=COLOURS.get(m), alpha=0.12, lw=0)
            d = default_level(sw, GROUP_RIG[g])
            ax.axvline(d, color="k", ls=":", lw=1)
            cx = crossover(list(x), [b for _, b in have], met, log=sw.log)
            if cx.interval is not None:
                ax.axvspan(*cx.interval, color="grey", alpha=0.15)
            for c in cx.levels:
                ax.axvline(c, color="grey", ls="--", lw=1)
            if sw.log and np.all(x > 0):
                ax.set_xscale("log")
                ax.minorticks_off()
            ax.set_xticks(x, [f"{v:g}" for v in x])
            ax.set_ylabel(METRICS[met][2])
            ax.set_xlabel(f"{sw.name} ({sw.unit})")
            if i == 0:
                ax.set_title(f"{GROUP_TITLE[g]} (dotted: default)", fontsize=9)
            if i == 0 and j == 0:
                ax.legend(fontsize=6)
    fig.suptitle(f"{key}: {sw.title}", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def pair_figure(data: MapData, path: Path) -> Path | None:
    pts = [p for p in data.points if p.sweep == PAIR_KEY]
    if not pts:
        return None
    xs = sorted({p.levels[1] for p in pts})
    ys = sorted({p.levels[0] for p in pts})
    groups = list(data.groups)
    fig = Figure(figsize=(4.0 * len(groups), 3.8))
    methods = list(data.methods)
    for j, g in enumerate(groups):
        ax = fig.add_subplot(1, len(groups), j + 1)
        grid = pair_grid(data, g, ys, xs)
        for r, row in enumerate(grid):
            for c, w in enumerate(row):
                if w is None:
                    continue
                ax.add_patch(_rect(c, r, COLOURS.get(w[0], "#cccccc")))
                ax.text(c, r, f"{method_label(w[0])}\nFF {w[1]:.0f}", ha="center", va="center",
                        fontsize=6, color="white")  # fmt: skip
        ax.set_xlim(-0.5, len(xs) - 0.5)
        ax.set_ylim(-0.5, len(ys) - 0.5)
        ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs])
        ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys])
        ax.set_xlabel(f"{PAIR[1]} ({SWEEP_BY_KEY[PAIR[1]].unit})")
        ax.set_ylabel(f"{PAIR[0]} ({SWEEP_BY_KEY[PAIR[0]].unit})")
        ax.set_title(f"{GROUP_TITLE[g]}: winner", fontsize=9)
    handles = [_rect(0, 0, COLOURS[m]) for m in methods if m in COLOURS]
    fig.legend(handles, [method_label(m) for m in methods if m in COLOURS], fontsize=6,
               loc="lower center", ncol=len(handles))  # fmt: skip
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    return _save(fig, path)


def _rect(c: float, r: float, colour: str):
    from matplotlib.patches import Rectangle

    return Rectangle((c - 0.5, r - 0.5), 1.0, 1.0, color=colour)


def write_figures(data: MapData, folder: Path, rel: str) -> dict[str, str]:
    """Every figure into folder; key -> path as the document links it (rel/<name>)."""
    out = {}
    for key in SWEEP_BY_KEY:
        if sweep_figure(data, key, folder / f"regime_{key}.png") is not None:
            out[key] = f"{rel}/regime_{key}.png"
    if pair_figure(data, folder / "regime_pair.png") is not None:
        out[PAIR_KEY] = f"{rel}/regime_pair.png"
    return out
