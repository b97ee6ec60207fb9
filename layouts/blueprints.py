"""Rerun blueprints of the visual debugger, defined in code (the .rbl files are generated).

Four layouts over the entity tree of ``layouts.entities`` (documented in docs/app.md):
- ``overview``: which attempt, window and time is shown (a title), the 3D scene with the
  keyframe frusta and their images, the images with their samples, the checks table, the
  outcome log, the evidence of each check category, error / timing / margin plots;
- ``failure_diagnosis``: the checks and the evidence first, then the failure log,
  parameters and the per-window overview on ``sensor_time``;
- ``scale_grid``: the inlier points coloured by region next to the scale grid and labels;
- ``baselines``: the baselines' own stages: LC's aligned trajectory among the keyframes, the
  tracker's features and the model's depth at them on the keyframe images, Dong-Si's poses,
  the per-keyframe depth affines of Dep.(AB) / Dep.(Const.).

``write_rbl(out_dir)`` writes ``<name>.rbl`` for each; ``python -m layouts.blueprints``
regenerates the files shipped in ``layouts/``. The recording application id is ``ffinit``:
the stock viewer applies an .rbl only to recordings of the same application id. The
blueprint is sent once with the recording (view names cannot follow the attempts; the
``diagnostics/attempt`` title and the evidence plots' own titles say which attempt they show).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import rerun.blueprint as rrb

from layouts import entities as E
from layouts.entities import BOX, PLOTS

APPLICATION_ID = "ffinit"


#: Keyframe views in one row; more keyframes make a grid of this many columns at most.
STRIP_COLUMNS = 8


def _camera_views(num_keyframes: int) -> list[rrb.Spatial2DView]:
    """One 2D view per keyframe, at its Pinhole: the image with its samples and tracks."""
    return [
        rrb.Spatial2DView(origin=E.CAMERA_KF.format(i=i), name=f"kf{i}")
        for i in range(num_keyframes)
    ]


def image_strip(num_keyframes: int) -> rrb.Container:
    """The keyframe views: a row, or a grid for more than STRIP_COLUMNS keyframes (the sink
    sends the layout again when an attempt's keyframe count differs from its views)."""
    views = _camera_views(num_keyframes)
    if num_keyframes <= STRIP_COLUMNS:
        return rrb.Horizontal(*views)
    return rrb.Grid(*views, grid_columns=min(STRIP_COLUMNS, -(-num_keyframes // 2)))


def _errors_view() -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(origin=E.ERRORS_ROOT, name="errors (gravity °, v m/s, scale %)")


def _title_view() -> rrb.TextDocumentView:
    return rrb.TextDocumentView(origin=E.ATTEMPT, name="shown: attempt · window · time")


def _checks_view() -> rrb.TextDocumentView:
    return rrb.TextDocumentView(origin=E.CHECKS, name="checks (measured, threshold, margin)")


def _evidence_tabs() -> rrb.Tabs:
    """One tab per check category, a grid of its plots (each a 2D view of its pixel box)."""
    bounds = rrb.VisualBounds2D(x_range=[0.0, BOX[0]], y_range=[0.0, BOX[1]])
    tabs = []
    for category, names in PLOTS.items():
        views = [
            rrb.Spatial2DView(
                origin=E.EVIDENCE.format(category=category, plot=name),
                name=f"{category}: {name}",
                visual_bounds=bounds,
            )
            for name in names
        ]
        tabs.append(rrb.Grid(*views, name=f"evidence {category}"))
    return rrb.Tabs(*tabs, name="evidence")


def _time_panel() -> rrb.TimePanel:
    """Follow the ``attempt`` timeline: the newest attempt is what the viewer shows."""
    return rrb.TimePanel(timeline="attempt", play_state="following", state="collapsed")


def overview(num_keyframes: int = 5, marker: bool = False) -> rrb.Blueprint:
    """The default layout: what an attempt estimated against the truth, which checks it
    passed by how much, and the evidence of each. marker: a view of diagnostics/marker
    (app/viewer_marker.py) beside the title."""
    title: rrb.View | rrb.Container = _title_view()
    if marker:
        title = rrb.Horizontal(
            title, rrb.Spatial2DView(origin=E.MARKER, name="marker"), column_shares=[4, 1]
        )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                title,
                rrb.Spatial3DView(
                    origin=E.WORLD,
                    name="scene (G, origin at I0)",
                    contents=[f"+ {E.WORLD}/**", f"- {E.POINTS_REGIONS}"],
                ),
                image_strip(num_keyframes),
                row_shares=[1, 6, 2],
            ),
            rrb.Vertical(
                rrb.Tabs(
                    _checks_view(),
                    rrb.TextLogView(origin=E.FAILURE, name="outcome"),
                    rrb.TextDocumentView(origin=E.PARAMS_TEXT, name="parameters"),
                ),
                _evidence_tabs(),
                rrb.Tabs(
                    _errors_view(),
                    rrb.TimeSeriesView(origin=E.MARGINS_ROOT, name="check margins (%)"),
                    rrb.TimeSeriesView(origin=E.TIMING_ROOT, name="timing ms"),
                    rrb.TimeSeriesView(
                        origin=E.TRACK_ERROR, name="track error m (track toggle, sensor_time)"
                    ),
                ),
                row_shares=[3, 3, 2],
            ),
            column_shares=[3, 2],
        ),
        _time_panel(),
        collapse_panels=False,
    )


def failure_diagnosis(num_keyframes: int = 5) -> rrb.Blueprint:
    """Which check failed, by how much, why, and where along the sequence."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                _title_view(),
                _checks_view(),
                rrb.TextLogView(origin=E.FAILURE, name="failure log"),
                rrb.TextDocumentView(origin=E.PARAMS_TEXT, name="parameters"),
                rrb.TextLogView(origin=E.OVERVIEW_ROOT, name="overview (sensor_time)"),
                row_shares=[1, 4, 2, 2, 2],
            ),
            rrb.Vertical(
                _evidence_tabs(),
                rrb.BarChartView(origin=E.SINGULAR_VALUES, name="singular values"),
                rrb.TimeSeriesView(origin=E.INLIER_RATIO, name="RANSAC inlier ratio"),
                rrb.TimeSeriesView(origin=E.OVERVIEW_ROOT, name="overview gravity error °"),
                image_strip(num_keyframes),
                row_shares=[4, 1, 1, 1, 2],
            ),
        ),
        _time_panel(),
    )


def scale_grid() -> rrb.Blueprint:
    """Regional scales: inliers coloured by region next to the grid with its labels."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(
                origin=E.WORLD,
                name="regions",
                contents=[
                    f"+ {E.POINTS_REGIONS}",
                    f"+ {E.SCALE_GRID}",
                    f"+ {E.KEYFRAMES_ROOT}/**",
                ],
            ),
            rrb.Spatial3DView(
                origin=E.WORLD,
                name="inlier / outlier",
                contents=[f"+ {E.POINTS_SAMPLED}", f"+ {E.SCALE_GRID}", f"+ {E.GRAVITY_ROOT}/**"],
            ),
            rrb.Vertical(
                _title_view(),
                rrb.Spatial2DView(
                    origin=E.EVIDENCE.format(category="nl", plot="residual_regions"),
                    name="residual per region",
                ),
                _errors_view(),
                rrb.TextLogView(origin=E.FAILURE),
            ),
            column_shares=[2, 2, 1],
        ),
        _time_panel(),
    )


def baselines(num_keyframes: int = 5) -> rrb.Blueprint:
    """The baselines' stages (lc, dongsi, dep_ab, dep_const) next to their title, checks and
    outcome."""
    affine = [
        rrb.BarChartView(
            origin=E.DEPTH_AFFINE.format(estimate=stage, affine=param),
            name=f"depth {param} per keyframe ({stage})",
        )
        for stage in E.ESTIMATE_STAGES
        for param in E.AFFINE_PARAMS
    ]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(
                    origin=E.WORLD,
                    name="keyframes and LC's aligned trajectory",
                    contents=[
                        f"+ {E.KEYFRAMES_ROOT}/**",
                        f"+ {E.ALIGNED_TRAJECTORY}",
                        f"+ {E.GRAVITY_ROOT}/**",
                    ],
                ),
                image_strip(num_keyframes),
                row_shares=[3, 1],
            ),
            rrb.Vertical(
                _title_view(),
                _checks_view(),
                rrb.TextLogView(origin=E.FAILURE, name="outcome"),
                rrb.TextDocumentView(origin=E.POSE_SELECTION, name="Dong-Si poses"),
                rrb.Grid(*affine),
                _errors_view(),
            ),
            column_shares=[3, 2],
        ),
        _time_panel(),
    )


LAYOUTS: dict[str, Callable[[], rrb.Blueprint]] = {
    "overview": overview,
    "failure_diagnosis": failure_diagnosis,
    "scale_grid": scale_grid,
    "baselines": baselines,
}


def write_rbl(out_dir: Path | str) -> list[Path]:
    """Write every layout as ``<out_dir>/<name>.rbl`` (atomically) and return the paths."""
    from ffinit_core.io.atomic import atomic_path

    out = Path(out_dir)
    paths = []
    for name, make in LAYOUTS.items():
        target = out / f"{name}.rbl"
        with atomic_path(target, suffix=".rbl") as tmp:
            make().save(APPLICATION_ID, tmp)
            tmp.chmod(0o644)  # mkstemp creates 0600; the files are shipped
        paths.append(target)
    return paths


if __name__ == "__main__":  # pragma: no cover - regenerates layouts/*.rbl
    for p in write_rbl(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent):
        print(p)
