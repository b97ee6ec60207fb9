"""Rerun blueprints of the visual debugger, defined in code (the .rbl files are generated).

Four layouts over the entity tree of ``app.entities`` (documented in docs/app.md):
- ``overview``: 3D scene, keyframe images with samples, error / timing plots, failure log;
- ``failure_diagnosis``: failure log and parameters first, then singular values, inlier
  ratio and the per-window overview on ``sensor_time``;
- ``scale_grid``: the inlier points coloured by region next to the scale grid and labels;
- ``baselines``: the baselines' own stages: LC's aligned trajectory among the keyframes, the
  tracker's features and the model's depth at them on the keyframe images, Dong-Si's poses,
  the per-keyframe depth affines of Dep.(AB) / Dep.(Const.).

``write_rbl(out_dir)`` writes ``<name>.rbl`` for each; ``python -m layouts.blueprints``
regenerates the files shipped in ``layouts/``. The recording application id is ``ffinit``:
the stock viewer applies an .rbl only to recordings of the same application id.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import rerun.blueprint as rrb

from app import entities as E

APPLICATION_ID = "ffinit"


def _camera_views(num_keyframes: int) -> list[rrb.Spatial2DView]:
    return [
        rrb.Spatial2DView(origin=E.CAMERA_KF.format(i=i), name=f"kf{i}")
        for i in range(num_keyframes)
    ]


def _errors_view() -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(origin=E.ERRORS_ROOT, name="errors (gravity °, v m/s, scale %)")


def _time_panel() -> rrb.TimePanel:
    """Follow the ``attempt`` timeline: the newest attempt is what the viewer shows."""
    return rrb.TimePanel(timeline="attempt", play_state="following", state="collapsed")


def overview(num_keyframes: int = 5) -> rrb.Blueprint:
    """The default layout: what an attempt estimated against the truth, and why it failed."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(
                    origin=E.WORLD,
                    name="scene (G, origin at I0)",
                    contents=[f"+ {E.WORLD}/**", f"- {E.POINTS_REGIONS}"],
                ),
                rrb.Horizontal(*_camera_views(num_keyframes)),
                row_shares=[3, 1],
            ),
            rrb.Vertical(
                rrb.TextLogView(origin=E.FAILURE, name="outcome"),
                _errors_view(),
                rrb.TimeSeriesView(origin=E.TIMING_ROOT, name="timing ms"),
                rrb.TextDocumentView(origin=E.PARAMS_TEXT, name="parameters"),
            ),
            column_shares=[3, 2],
        ),
        _time_panel(),
        collapse_panels=False,
    )


def failure_diagnosis(num_keyframes: int = 5) -> rrb.Blueprint:
    """Which check failed, by how much, and where along the sequence."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.TextLogView(origin=E.FAILURE, name="failure log"),
                rrb.TextDocumentView(origin=E.PARAMS_TEXT, name="parameters"),
                rrb.TextLogView(origin=E.OVERVIEW_OUTCOME, name="overview (sensor_time)"),
            ),
            rrb.Vertical(
                rrb.BarChartView(origin=E.SINGULAR_VALUES, name="singular values"),
                rrb.TimeSeriesView(origin=E.INLIER_RATIO, name="RANSAC inlier ratio"),
                rrb.TimeSeriesView(origin=E.OVERVIEW_ROOT, name="overview gravity error °"),
                rrb.Horizontal(*_camera_views(num_keyframes)),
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
            rrb.Vertical(_errors_view(), rrb.TextLogView(origin=E.FAILURE)),
            column_shares=[2, 2, 1],
        ),
        _time_panel(),
    )


def baselines(num_keyframes: int = 5) -> rrb.Blueprint:
    """The baselines' stages (lc, dongsi, dep_ab, dep_const) next to their outcome."""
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
                rrb.Horizontal(*_camera_views(num_keyframes)),
                row_shares=[3, 1],
            ),
            rrb.Vertical(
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
