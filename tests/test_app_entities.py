"""One table of Rerun entity paths: docs, the sink's recordings and the layouts agree with it."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from app.recording import new_stream, read_rrd_bytes
from app.rerun_sink import RerunSink
from ffinit_core.init.records import Failure
from layouts import entities as E
from layouts.blueprints import LAYOUTS

try:  # pytest's rootdir or the tests folder on sys.path
    from tests.test_app_fakes import fake_attempt, fake_grid, fake_sequence
except ImportError:  # pragma: no cover
    from test_app_fakes import fake_attempt, fake_grid, fake_sequence

ROOT = Path(__file__).resolve().parents[1]


def table_paths() -> set[str]:
    """The table with its fixed choices expanded (free placeholders such as {i} stay)."""
    return {p for t in E.ENTITY_PATHS for p in E.expand(t)}


def expand_braces(path: str) -> list[str]:
    """``a/{x,y}/b`` -> ``a/x/b``, ``a/y/b`` (the docs' spelling of alternatives)."""
    m = re.search(r"\{([^{}]*,[^{}]*)\}", path)
    if m is None:
        return [path]
    out = []
    for alt in m.group(1).split(","):
        out += expand_braces(path[: m.start()] + alt + path[m.end() :])
    return out


def docs_table_paths() -> set[str]:
    text = (ROOT / "docs" / "app.md").read_text()
    section = text.split("## Entity paths", 1)[1].split("\n## ", 1)[0]
    paths = set()
    for line in section.splitlines():
        if line.startswith("| `"):
            first_cell = line.split("|")[1]
            for p in re.findall(r"`([^`]+)`", first_cell):
                paths.update(expand_braces(p))
    return paths


def readme_paths() -> set[str]:
    text = (ROOT / "README.md").read_text()
    section = text.split("## Rerun entity paths", 1)[1].split("\n## ", 1)[0]
    names = re.findall(r"`([a-z_]+/[^`]*)`", section)
    return {p for n in names if not n.startswith("docs/") for p in expand_braces(n)}


def test_template_matching_on_hand_written_paths():
    assert E.template_of("world/keyframes/estimate/kf3/image") == E.IMAGE
    assert E.template_of("world/keyframes/estimate/kf3/image/samples") == E.SAMPLES_2D
    assert E.template_of("world/keyframes/truth/kf12") == E.KEYFRAME
    assert E.template_of("diagnostics/margins/obs.low_rotation") == E.MARGIN
    assert E.template_of("diagnostics/evidence/nl/cost") == E.EVIDENCE
    assert E.template_of("overview/0123abcd/outcome") == E.OVERVIEW_OUTCOME
    assert E.template_of("diagnostics/errors/scale_pct/refined") == E.ERROR
    assert E.template_of("diagnostics/compare/dongsi/total_ms") == E.COMPARE_METRIC
    assert E.template_of("/world") == E.WORLD
    for bad in (
        "world/gravity/sideways",
        "world/keyframes/truth/kf3/image",  # images sit under the estimate cameras only
        "diagnostics/errors/x/linear",
        "diagnostics/evidence/xyz/cost",
        "overview/outcome",
    ):
        assert E.template_of(bad) is None, bad
    assert E.expand(E.GRAVITY) == [f"world/gravity/{g}" for g in ("linear", "refined", "truth")]
    assert len(E.expand(E.ERROR)) == 3 * 2 and len(E.expand(E.COMPARE_METRIC)) == 4
    assert E.is_heavy("world/points/all") and not E.is_heavy("world/scale_grid")


def test_docs_entity_table_is_the_table():
    docs = docs_table_paths()
    assert len(docs) > 20
    assert docs == table_paths(), (docs - table_paths(), table_paths() - docs)


def test_readme_names_only_table_paths():
    names = readme_paths()
    assert len(names) >= 15
    assert names <= table_paths(), names - table_paths()


def record_everything() -> dict:
    """One memory recording holding every kind of log call the sink makes."""
    from ffinit_core.features.klt import Tracks

    rec = new_stream()
    mem = rec.memory_recording()
    sink = RerunSink(rec, sequence=fake_sequence(), grid=fake_grid(), marker=True)
    ok = fake_attempt(n_kf=3)
    pixels = np.zeros((4, 3, 2))
    ok.insert(7, ("tracks", Tracks(pixels, np.ones((4, 3), bool))))
    for k, item in enumerate(baseline_records(ok)):  # right after "tracks", in STAGES order
        ok.insert(8 + k, item)
    failed = fake_attempt(fail=Failure("obs", "obs.low_rotation", "rotation 6° < 10°", 6, 10))
    for k, stages in enumerate((ok, failed)):
        result = stages[-1][1]
        sink.begin_attempt(k, result.t_new_ns, {"K": 100})
        for stage, record in stages:
            sink.on_stage(stage, record)
        if k == 0:
            other = fake_attempt(seed=3)[-1][1]
            sink.log_compare({"ff": result, "sc": other, "dongsi": other})
            sink.log_track(fake_track(result.t_new_ns))
        sink.log_exception(RuntimeError("boom"))
        sink.end_attempt()
        sink.log_request(k, {"K": 100}, "ran")
        sink.log_overview_config("0123abcd", {"K": 100})
        sink.log_overview_entry(result.t_new_ns, "success", "ok", 1.5, "0123abcd")
    rec.flush()
    return read_rrd_bytes(mem.drain_as_bytes())


def fake_track(t0_ns: int):
    """A TrackOutcome-like record of 5 rows (what RerunSink.log_track reads)."""
    from types import SimpleNamespace

    p = np.cumsum(np.full((5, 3), 0.1), axis=0)
    return SimpleNamespace(
        t_ns=t0_ns + np.arange(5) * 50_000_000, p_est=p, p_true=p + 0.01, R_align=np.eye(3),
        t_align=np.zeros(3), error_m=np.full(5, 0.017), traj_ate_m=0.017, win_ate_m=0.01,
        failure=None,
    )  # fmt: skip


def baseline_records(stages: list) -> list[tuple[str, object]]:
    """The baselines' stage records for a fake attempt's window (frame_tracks, pose_selection,
    depth_priors, depth_affine, aligned_trajectory) with known contents."""
    from ffinit_core.baselines.records import (
        AlignedTrajectory,
        DepthAffine,
        DepthPriors,
        PoseSelection,
    )
    from ffinit_core.features.tracker import FrameTracks

    window = dict(stages)["window"]
    n, t = len(window.t_ns), np.asarray(window.t_ns)
    uv = np.zeros((4, n, 2))
    tracks = FrameTracks(np.arange(4), np.asarray(window.frame_index), t, uv * 0, uv)
    sel = PoseSelection(window.frame_index, t, np.arange(4), np.full(4, 2), 2, 12.0)
    priors = DepthPriors(np.arange(4), np.zeros(4, int), np.full((4, 2), 10.0), np.ones(4))
    aligned = AlignedTrajectory(np.repeat(np.eye(3)[None], n, 0), np.zeros((n, 3)),
                                np.zeros((n, 3)), 2.0, np.zeros(3), 1e-3, 9.8)  # fmt: skip
    return [
        ("frame_tracks", tracks),
        ("pose_selection", sel),
        ("depth_priors", priors),
        ("aligned_trajectory", aligned),
        ("depth_affine", DepthAffine(np.array([0]), np.array([1.3]), np.array([0.2]), "linear")),
        ("depth_affine_refined",
         DepthAffine(np.arange(n), np.full(n, 1.3), np.full(n, 0.2), "refined")),
    ]  # fmt: skip


def test_sink_logs_only_table_paths_and_every_table_path():
    logged = [p for p in record_everything() if not p.startswith("__")]
    unknown = [p for p in logged if E.template_of(p) is None]
    assert unknown == []
    used = {E.template_of(p) for p in logged}
    assert used == set(E.ENTITY_PATHS), set(E.ENTITY_PATHS) - used
    # the fixed choices are all logged too (e.g. the three gravity arrows, six errors)
    for template in (E.GRAVITY, E.ERROR, E.COMPARE_METRIC):
        for path in E.expand(template):
            if "{" not in path:
                assert path in logged, path
    assert {f"world/compare/{m}" for m in ("ff", "sc", "dongsi")} <= set(logged)


def _views(node):
    if hasattr(node, "origin"):
        yield node
    else:
        for child in getattr(node, "contents", None) or ():
            yield from _views(child)


def test_layouts_use_table_paths():
    concrete = {p.replace("{i}", str(i)) for p in table_paths() for i in range(10)}

    def in_tree(path: str) -> bool:  # a table path or a group of them
        if E.template_of(path) is not None:
            return True
        return any(p == path or p.startswith(path + "/") for p in concrete)

    n = 0
    for name, make in LAYOUTS.items():
        for view in _views(make().root_container):
            origin = str(view.origin)
            assert in_tree(origin), (name, origin)
            contents = view.contents or ()
            for expr in [contents] if isinstance(contents, str) else contents:
                if not str(expr).startswith("$origin"):
                    path = expr.lstrip("+- ").removesuffix("/**")
                    assert in_tree(path), (name, expr)
            n += 1
    assert n >= 15
