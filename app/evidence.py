"""The evidence behind an attempt's checks, per category, as plots both views draw.

A failed check says *that* a number crossed its threshold; the evidence says *why*:
obs — the window's gyro norm, its integrated rotation against the gate, the accelerometer
excitation, frames and samples against their minimums; lin — the singular values against
the rank threshold, the RANSAC inlier ratio over the hypotheses; nl — the residual of every
keyframe and region against the residual threshold, the cost per iteration; cov — the
eigenvalues of the newest state's covariance.

Everything comes from the ``InitResult`` alone (its checks, excitation, linear_info, traces,
refined residuals, covariance, params), so the panel, which keeps only the current result,
and the Rerun sink draw the same plots. ``evidence_plots(result)`` gives the ``Plot`` data,
``layout(plot)`` its geometry in a pixel box (y down, the same for both renderers), ``svg``
the panel's drawing; app/rerun_sink.py logs the geometry as 2D line strips and labels.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass, field

import numpy as np

from ffinit_core.init.records import CATEGORY_DOC, InitResult
from ffinit_core.types import NS_PER_S
from layouts.entities import BOX

#: Inner margins of the plot box (layouts.entities.BOX): left, right, top, bottom (pixels).
MARGIN = (46.0, 10.0, 30.0, 24.0)
CURVE = (40, 110, 240)
THRESHOLD = (220, 40, 40)
BAR = (150, 150, 150)
BAD = (220, 40, 40)
AXIS = (120, 120, 120)
TEXT = (60, 60, 60)


@dataclass(frozen=True)
class Plot:
    """One evidence plot: y over x as a line or as bars, against an optional threshold.

    key: ``<category>/<name>`` (the Rerun entity below diagnostics/evidence);
    labels: one per bar (bars only); bad: bars on the wrong side of the threshold;
    log_y: y drawn as log10 (values <= 0 are left out); note: one line of numbers.
    """

    key: str
    title: str
    x: np.ndarray
    y: np.ndarray
    kind: str = "line"
    xlabel: str = ""
    ylabel: str = ""
    threshold: float | None = None
    threshold_label: str = ""
    log_y: bool = False
    labels: tuple[str, ...] = ()
    bad: tuple[bool, ...] = ()
    note: str = ""

    @property
    def category(self) -> str:
        return self.key.split("/", 1)[0]


@dataclass
class Geometry:
    """A plot laid out in its pixel box (y down): strips [(points [k,2], rgb, width)],
    texts [(x, y, text, rgb)] anchored at their left end."""

    width: float
    height: float
    strips: list[tuple[np.ndarray, tuple[int, int, int], float]] = field(default_factory=list)
    texts: list[tuple[float, float, str, tuple[int, int, int]]] = field(default_factory=list)


# ---------------------------------------------------------------------- number formatting
def fmt(value: float | None, unit: str = "", digits: int = 3) -> str:
    """A number in plain units for people: 1030 ms, 0.584 px, 37.9 deg, 1e+8, 1.5e-5; "–" if
    none.

    Three significant digits without trailing zeros, no exponent between 1e-3 and 1e6
    (integers as integers)."""
    if value is None:
        return "–"
    v = float(value)
    if not math.isfinite(v):
        return "∞" if v > 0 else ("-∞" if v < 0 else "–")
    a = abs(v)
    if a == 0:
        text = "0"
    elif a >= 1e6 or a < 1e-3:
        mantissa, exponent = f"{v:.{max(digits - 1, 0)}e}".split("e")
        if "." in mantissa:
            mantissa = mantissa.rstrip("0").rstrip(".")
        text = f"{mantissa}e{exponent[0]}{int(exponent[1:])}"
    elif float(v).is_integer() and a >= 1:
        text = str(int(v))
    else:
        decimals = max(digits - 1 - int(math.floor(math.log10(a))), 0)
        text = f"{v:.{decimals}f}"
        if "." in text:
            text = text.rstrip("0").rstrip(".")
    return f"{text} {unit}".rstrip() if unit else text


def fmt_ms(ms: float | None) -> str:
    """Milliseconds: 1030 ms, 80 ms, 2.2 ms."""
    if ms is None or not math.isfinite(float(ms)):
        return "–"
    return f"{ms:.0f} ms" if abs(ms) >= 10 else f"{ms:.1f} ms"


# ---------------------------------------------------------------------- the plots
def evidence_plots(result: InitResult) -> list[Plot]:
    """Every plot the attempt has data for, in category order (obs, lin, nl, cov)."""
    return [*_obs(result), *_lin(result), *_nl(result), *_cov(result)]


def _param(result: InitResult, name: str) -> float | None:
    value = (result.params or {}).get(name)
    return None if value is None else float(value)


def _obs(result: InitResult) -> list[Plot]:
    out: list[Plot] = []
    exc = result.excitation
    if exc is not None and len(exc.t_ns) > 1:
        t_ms = (np.asarray(exc.t_ns) - exc.t_ns[0]) / NS_PER_S * 1e3
        mid = 0.5 * (t_ms[1:] + t_ms[:-1])
        gate = _param(result, "min_rotation")
        total = float(exc.rotation_deg[-1])
        out.append(
            Plot(
                "obs/rotation",
                "integrated rotation vs gate",
                t_ms,
                np.asarray(exc.rotation_deg),
                xlabel="ms in window",
                ylabel="deg",
                threshold=gate,
                threshold_label=f"gate {fmt(gate, '°')}",
                note=f"{fmt(total, '°')} over {fmt(t_ms[-1], 'ms')}",
            )
        )
        out.append(
            Plot(
                "obs/gyro",
                "gyro norm |ω|",
                mid,
                np.degrees(np.asarray(exc.gyro_norm)),
                xlabel="ms in window",
                ylabel="deg/s",
                note=f"mean {fmt(float(np.degrees(np.mean(exc.gyro_norm))), '°/s')}",
            )
        )
        out.append(
            Plot(
                "obs/accel",
                "accelerometer |a|",
                mid,
                np.asarray(exc.accel_norm),
                xlabel="ms in window",
                ylabel="m/s²",
                note=f"excitation: std |a| = {fmt(exc.accel_std, 'm/s²')}",
            )
        )
    counts = [c for c in result.checks if c.name in _COUNT_CHECKS and c.measured is not None]
    if counts:
        ratio = np.array([c.measured / max(c.threshold or 1.0, 1e-12) for c in counts])
        labels = tuple(
            f"{_COUNT_CHECKS[c.name]} {fmt(c.measured)}/{fmt(c.threshold)}" for c in counts
        )
        out.append(
            Plot(
                "obs/counts",
                "frames, samples, tracks / minimum",
                np.arange(len(counts), dtype=float),
                ratio,
                kind="bar",
                ylabel="× minimum",
                threshold=1.0,
                threshold_label="minimum",
                labels=labels,
                bad=tuple(bool(r < 1.0) for r in ratio),
                log_y=bool(np.max(ratio) > 20),
            )
        )
    return out


_COUNT_CHECKS = {
    "obs.too_few_frames": "frames",
    "obs.too_few_samples": "samples",
    "obs.too_few_tracks": "tracks",
}


def _lin(result: InitResult) -> list[Plot]:
    out: list[Plot] = []
    info = result.linear_info or {}
    sv = np.asarray(info.get("singular_values") or [], float)
    if sv.size and sv[0] > 0:
        rtol = _param(result, "rank_rtol") or 1e-9
        max_cond = _param(result, "max_cond_block") or 1e8
        dongsi = "dongsi" in info
        thr = sv[0] / max_cond if dongsi else rtol * sv[0]
        label = f"σ1/{fmt(max_cond)}" if dongsi else f"rank: {fmt(rtol)}·σ1"
        cond = info.get("cond_block", info.get("cond"))
        out.append(
            Plot(
                "lin/singular_values",
                "singular values of the linear system",
                np.arange(sv.size, dtype=float),
                sv,
                kind="bar",
                ylabel="σ (log)",
                threshold=float(thr),
                threshold_label=label,
                log_y=True,
                labels=tuple(f"σ{k + 1}" for k in range(sv.size)),
                bad=tuple(bool(v <= thr) for v in sv),
                note=f"condition {'[v, g]' if dongsi else '[s, v] block'} "
                f"{fmt(cond)} (max {fmt(max_cond)}), full {fmt(info.get('cond'))}",
            )
        )
    trace = result.traces.get("ransac") or []
    if trace:
        x = np.array([t[0] for t in trace], float)
        y = np.array([t[1] for t in trace], float)
        thr = _param(result, "ransac_min_inliers")
        out.append(
            Plot(
                "lin/ransac",
                "RANSAC: best inlier ratio",
                np.concatenate([[0.0], x]),
                np.concatenate([[y[0]], y]),
                xlabel="hypotheses",
                ylabel="ratio",
                threshold=thr,
                threshold_label=f"min {fmt(thr)}",
                note=f"{int(x[-1])} hypotheses, best {fmt(100 * y[-1], '%')}",
            )
        )
    return out


def _nl(result: InitResult) -> list[Plot]:
    out: list[Plot] = []
    ref = result.refined
    thr = _param(result, "max_reproj_residual")
    if ref is not None:
        for key, values, what, prefix in (
            ("nl/residual_frames", ref.residual_px_frame, "residual per keyframe", "kf"),
            ("nl/residual_regions", ref.residual_px_region, "residual per region", "s"),
        ):
            if values is None or not np.any(np.isfinite(values)):
                continue
            v = np.asarray(values, float)
            worst = int(np.nanargmax(v))
            out.append(
                Plot(
                    key,
                    what,
                    np.arange(v.size, dtype=float),
                    np.nan_to_num(v, nan=0.0),
                    kind="bar",
                    ylabel="px",
                    threshold=thr,
                    threshold_label=f"max {fmt(thr, 'px')}",
                    labels=tuple(f"{prefix}{k}" for k in range(v.size)),
                    bad=tuple(bool(thr is not None and val > thr) for val in v),
                    note=f"worst {prefix}{worst}: {fmt(v[worst], 'px')}, mean "
                    f"{fmt(ref.mean_residual_px, 'px')}",
                )
            )
    trace = result.traces.get("refine") or []
    if trace:
        x = np.arange(len(trace), dtype=float)
        y = np.array([t[1] for t in trace], float)
        limit = _param(result, "lm_max_iterations")
        iters = ref.iterations if ref is not None else max(t[0] for t in trace)
        out.append(
            Plot(
                "nl/cost",
                "refinement cost per iteration",
                x,
                y,
                xlabel="iteration (all solves)",
                ylabel="cost (log)",
                log_y=True,
                note=f"{iters} iterations (limit {fmt(limit)}), cost {fmt(y[0])} → {fmt(y[-1])}",
            )
        )
    return out


def _cov(result: InitResult) -> list[Plot]:
    if result.covariance is None:
        return []
    eig = np.sort(np.linalg.eigvalsh(np.asarray(result.covariance.matrix, float)))
    return [
        Plot(
            "cov/eigenvalues",
            "newest-state covariance eigenvalues",
            np.arange(eig.size, dtype=float),
            eig,
            kind="bar",
            ylabel="λ (log)",
            log_y=True,
            labels=tuple(f"λ{k + 1}" for k in range(eig.size)),
            bad=tuple(bool(v <= 0) for v in eig),
            note=f"smallest {fmt(eig[0])} (must be > 0), largest {fmt(eig[-1])}",
        )
    ]


# ---------------------------------------------------------------------- layout
def _transform(values: np.ndarray, log: bool) -> np.ndarray:
    v = np.asarray(values, float)
    if not log:
        return v
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(v > 0, np.log10(np.where(v > 0, v, 1.0)), np.nan)


def layout(plot: Plot, title_prefix: str = "") -> Geometry:
    """The plot's strips and texts in its BOX (pixels, y down): frame, curve or bars, the
    threshold as a red line, min / max of the y axis, the title and the note."""
    W, H = BOX
    ml, mr, mt, mb = MARGIN
    geo = Geometry(W, H)
    y = _transform(plot.y, plot.log_y)
    thr = None
    if plot.threshold is not None:
        thr = float(_transform(np.array([plot.threshold]), plot.log_y)[0])
    finite = y[np.isfinite(y)]
    lo_hi = list(finite) + ([thr] if thr is not None and np.isfinite(thr) else [])
    if plot.kind == "bar" and not plot.log_y:
        lo_hi.append(0.0)
    y0, y1 = (min(lo_hi), max(lo_hi)) if lo_hi else (0.0, 1.0)
    if y1 - y0 < 1e-12:
        y0, y1 = y0 - 0.5, y1 + 0.5
    pad = 0.06 * (y1 - y0)
    y0, y1 = y0 - (0 if plot.kind == "bar" and not plot.log_y and y0 == 0 else pad), y1 + pad
    n = len(plot.x)
    if plot.kind == "bar":
        x0, x1 = -0.6, n - 0.4
    else:
        x0, x1 = (float(np.min(plot.x)), float(np.max(plot.x))) if n else (0.0, 1.0)
        if x1 - x0 < 1e-12:
            x0, x1 = x0 - 0.5, x1 + 0.5

    def px(xv, yv):
        u = ml + (np.asarray(xv, float) - x0) / (x1 - x0) * (W - ml - mr)
        v = H - mb - (np.asarray(yv, float) - y0) / (y1 - y0) * (H - mt - mb)
        return u, v

    frame = np.array([[ml, mt], [W - mr, mt], [W - mr, H - mb], [ml, H - mb], [ml, mt]])
    geo.strips.append((frame, AXIS, 0.6))
    if plot.kind == "bar":
        base = y0 if plot.log_y else 0.0
        half = 0.35
        for k in range(n):
            if not np.isfinite(y[k]):
                continue
            bad = bool(plot.bad[k]) if k < len(plot.bad) else False
            u0, v0 = px(k - half, base)
            u1, v1 = px(k + half, y[k])
            rect = np.array([[u0, v0], [u0, v1], [u1, v1], [u1, v0], [u0, v0]])
            geo.strips.append((rect, BAD if bad else BAR, 1.2))
            if k < len(plot.labels) and n <= 12:
                geo.texts.append((float(u0), H - mb + 12, plot.labels[k], TEXT))
    else:
        u, v = px(plot.x, y)
        ok = np.isfinite(v)
        if ok.sum() >= 2:
            geo.strips.append((np.column_stack([u[ok], v[ok]]), CURVE, 1.4))
        elif ok.sum() == 1:
            k = int(np.flatnonzero(ok)[0])
            dot = np.array([[u[k] - 3, v[k]], [u[k] + 3, v[k]]])
            geo.strips.append((dot, CURVE, 3.0))
        geo.texts.append((ml, H - 6, f"{fmt(x0)} … {fmt(x1)} {plot.xlabel}", TEXT))
    if thr is not None and np.isfinite(thr):
        _, vt = px(0.0, thr)
        geo.strips.append((np.array([[ml, vt], [W - mr, vt]]), THRESHOLD, 1.2))
        geo.texts.append((W - mr - 7 * len(plot.threshold_label) - 4, vt - 4,
                          plot.threshold_label, THRESHOLD))  # fmt: skip

    def tick(val: float) -> str:
        return fmt(10**val) if plot.log_y else fmt(val)

    geo.texts.append((2, mt + 8, tick(y1), TEXT))
    geo.texts.append((2, H - mb, tick(y0), TEXT))
    geo.texts.append((ml, 12, f"{title_prefix}{plot.title}", TEXT))
    if plot.note:
        geo.texts.append((ml, 25, plot.note, TEXT))
    return geo


# ---------------------------------------------------------------------- the panel's drawing
def svg(plot: Plot, title_prefix: str = "") -> str:
    """The plot as inline SVG (the panel); data-plot names it for tests."""
    geo = layout(plot, title_prefix)
    parts = [
        f'<svg data-plot="{html.escape(plot.key)}" viewBox="0 0 {geo.width:.0f} {geo.height:.0f}"'
        ' width="100%" style="background:#fafafa;display:block;margin:2px 0">'
    ]
    for pts, rgb, width in geo.strips:
        p = " ".join(f"{a:.1f},{b:.1f}" for a, b in pts)
        parts.append(
            f'<polyline points="{p}" fill="none" stroke="rgb{tuple(rgb)}" '
            f'stroke-width="{width:.1f}"/>'
        )
    for x, y, text, rgb in geo.texts:
        parts.append(
            f'<text x="{x:.1f}" y="{y:.1f}" font-size="10" fill="rgb{tuple(rgb)}">'
            f"{html.escape(text)}</text>"
        )
    parts.append("</svg>")
    return "".join(parts)


def legend_html() -> str:
    """What the categories mean, one line each."""
    rows = "".join(
        f"<div><b>{html.escape(cat)}</b> — {html.escape(doc)}</div>"
        for cat, doc in CATEGORY_DOC.items()
    )
    return f'<div id="ffinit-legend" style="font-size:0.75em;color:#555">{rows}</div>'


def legend_markdown() -> str:
    return "\n".join(f"- **{cat}** — {doc}" for cat, doc in CATEGORY_DOC.items())
