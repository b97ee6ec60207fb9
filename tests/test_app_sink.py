"""The Rerun sink writes every entity of its API with the right counts (read back by rerun)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from rerun.chunk import RrdReader

from app.recording import RecordingBook, column, new_stream, read_rrd, read_rrd_bytes
from app.rerun_sink import RerunSink
from app.rerun_stream import IMAGE_SCALE
from ffinit_core.errors import ConfigError
from ffinit_core.init.records import Failure
from layouts.blueprints import overview

try:  # pytest's rootdir or the tests folder on sys.path
    from tests.test_app_fakes import fake_attempt, fake_grid, fake_sequence
except ImportError:  # pragma: no cover
    from test_app_fakes import fake_attempt, fake_grid, fake_sequence


#: The fake grid (64 x 48 px) at the display scale.
SHOWN = [64 * IMAGE_SCALE, 48 * IMAGE_SCALE]


def by_attempt(batches, name):
    """{attempt: row} of one column (chunks may come back in any order)."""
    out = {}
    for b in batches:
        if name in b.schema.names and "attempt" in b.schema.names:
            attempts, values = b.column("attempt").to_pylist(), b.column(name).to_pylist()
            out.update(zip(attempts, values, strict=True))
    return out


def run_sink(attempts, book=None):
    rec = new_stream()
    mem = rec.memory_recording()
    sink = RerunSink(rec, sequence=fake_sequence(), grid=fake_grid(), book=book)
    for k, stages in enumerate(attempts):
        sink.begin_attempt(k, stages[-1][1].t_new_ns, {"K": 100 + k, "method": "ff"})
        for stage, record in stages:
            sink.on_stage(stage, record)
        sink.end_attempt()
    rec.flush()
    return read_rrd_bytes(mem.drain_as_bytes())


def test_sink_logs_every_entity_with_right_counts():
    stages = fake_attempt(n_kf=5, n=3, per_frame=20, outliers_per_frame=4)
    ent = run_sink([stages])
    records = dict(stages)
    # sampled points = inliers + outliers, class ids as the RANSAC mask says
    ids = column(ent["world/points/sampled"], "Points3D:class_ids")[0]
    assert len(ids) == len(records["samples"]) == 80
    assert ids.count(0) == int(records["ransac"].inlier_mask.sum()) == 64
    assert ids.count(1) == 16
    # regions view holds the inliers only
    assert len(column(ent["world/points/regions"], "Points3D:positions")[0]) == 64
    # 9 region scales for n = 3, labelled with the refined values
    labels = column(ent["world/scale_grid"], "LineStrips3D:labels")[0]
    assert len(labels) == 9 and labels[0].startswith("s0=1.950")
    assert len(column(ent["world/scale_grid"], "LineStrips3D:strips")[0]) == 9
    # three gravity arrows, each one unit vector from the origin
    for name in ("linear", "refined", "truth"):
        vec = np.array(column(ent[f"world/gravity/{name}"], "Arrows3D:vectors")[0])
        assert vec.shape == (1, 3) and np.isclose(np.linalg.norm(vec), 1.0)
    # the refined estimate defines W, so its arrow points straight down
    down = np.array(column(ent["world/gravity/refined"], "Arrows3D:vectors")[0][0])
    assert np.allclose(down, [0, 0, -1], atol=1e-6)
    truth = np.array(column(ent["world/gravity/truth"], "Arrows3D:vectors")[0][0])
    g_true, g_ref = records["result"].truth.g_I0, records["refined"].g_I0
    angle = np.degrees(np.arccos(np.clip(truth @ down, -1, 1)))
    expected = np.degrees(np.arccos(g_true @ g_ref / 9.81**2))
    assert np.isclose(angle, expected, atol=1e-4)
    # N keyframes, estimate and truth, each with a transform and a (static) pinhole; the
    # images and their samples are children of the estimate cameras (Rerun's SfM layout)
    for which in ("estimate", "truth"):
        kfs = [p for p in ent if p.startswith(f"world/keyframes/{which}/kf") and p.count("/") == 3]
        assert sorted(kfs) == [f"world/keyframes/{which}/kf{i}" for i in range(5)]
        # at the display scale (the fake grid is 64 x 48 px)
        assert column(ent[f"world/keyframes/{which}/kf0"], "Pinhole:resolution")[0] == [SHOWN]
        assert len(column(ent[f"world/keyframes/{which}/kf0"], "Transform3D:translation")) == 1
    # images and samples per keyframe; frame 0 has no samples
    for i in range(5):
        assert f"world/keyframes/estimate/kf{i}/image" in ent
        samples = ent[f"world/keyframes/estimate/kf{i}/image/samples"]
        n_px = len(column(samples, "Points2D:positions")[0])
        assert n_px == (0 if i == 0 else 20)
    assert not [p for p in ent if p.startswith("world/keyframes/truth/") and "image" in p]
    # all predicted points with conf > 0 at stride 8 (one invalid cell per frame at (0, 0))
    n_all = len(column(ent["world/points/all"], "Points3D:positions")[0])
    assert n_all == 5 * (len(range(0, 48, 8)) * len(range(0, 64, 8)) - 1)
    # diagnostics
    for key in ("gravity_deg", "velocity_mps", "scale_pct"):
        for stage in ("linear", "refined"):
            val = column(ent[f"diagnostics/errors/{key}/{stage}"], "Scalars:scalars")[0][0]
            assert val == records["result"].errors[f"{key}_{stage}"]
    for stage, ms in records["result"].timing_ms.items():
        assert column(ent[f"diagnostics/timing_ms/{stage}"], "Scalars:scalars")[0][0] == ms
    assert column(ent["diagnostics/singular_values"], "BarChart:values")[0][0]["buffer"] == [
        50,
        20,
        10,
        5,
        2,
        1,
        0.5,
    ]
    assert column(ent["diagnostics/inlier_ratio"], "Scalars:scalars")[0][0] == 0.8
    assert column(ent["diagnostics/failure"], "TextLog:text")[0] == [
        "attempt 0 · t = 2.00 s: success"
    ]
    params = json.loads(column(ent["diagnostics/params"], "params_json")[0][0])
    assert params == {"K": 100, "method": "ff"}
    assert "diagnostics/params_text" in ent


def test_failing_attempt_logs_category_and_reason():
    fail = Failure("obs", "obs.low_rotation", "rotation 6.2° < 10°", 6.2, 10.0)
    ent = run_sink([fake_attempt(), fake_attempt(fail=fail)])
    text = by_attempt(ent["diagnostics/failure"], "TextLog:text")[1][0]
    # the whole message with attempt, time and the numbers (plain units, the margin)
    assert text == (
        "attempt 1 · t = 2.00 s: [obs] obs.low_rotation: rotation 6.2° < 10° "
        "(measured 6.2, threshold 10, margin -3.8)"
    )
    assert by_attempt(ent["diagnostics/failure"], "TextLog:level")[1] == ["WARN"]
    # nothing estimated: the success's linear/refined arrows are emptied (no Clear: see the
    # sink), the truth arrow still shown; no entity of the success stays visible
    for name in ("linear", "refined"):
        vectors = by_attempt(ent[f"world/gravity/{name}"], "Arrows3D:vectors")
        assert len(vectors[0]) == 1 and vectors[1] == []
    assert len(by_attempt(ent["world/gravity/truth"], "Arrows3D:vectors")[1]) == 1
    assert by_attempt(ent["world/points/sampled"], "Points3D:positions")[1] == []
    assert (
        by_attempt(ent["world/keyframes/estimate/kf2/image/samples"], "Points2D:positions")[1] == []
    )
    assert not [p for p, bs in ent.items() for b in bs if any("Clear" in n for n in b.schema.names)]
    # the estimate cameras stay (a Pinhole must not be cleared) with an invisible frustum
    depth = by_attempt(ent["world/keyframes/estimate/kf0"], "Pinhole:image_plane_distance")
    assert depth == {0: [pytest.approx(0.15)], 1: [pytest.approx(1e-4)]}


def test_attempt_timeline_and_sensor_time():
    a = fake_attempt(t_new_ns=3_000_000_000)
    b = fake_attempt(t_new_ns=3_500_000_000, seed=1)
    ent = run_sink([a, b])
    batches = ent["diagnostics/params"]
    attempts = [v for bt in batches for v in bt.column("attempt").to_pylist()]
    sensor = [v for bt in batches for v in bt.column("sensor_time").to_pylist()]
    assert attempts == [0, 1]
    # t0 = 1 s: sensor_time of the newest frames 2.0 s and 2.5 s
    assert [s.total_seconds() for s in sensor] == [2.0, 2.5]


def test_book_save_replays_every_attempt_and_refuses_overwrite(tmp_path):
    book = RecordingBook()
    run_sink([fake_attempt(seed=k) for k in range(3)], book=book)
    out = book.save(tmp_path / "s.rrd")
    ent = read_rrd(out)
    params = column(ent["diagnostics/params"], "params_json")
    assert [json.loads(p[0])["K"] for p in params] == [100, 101, 102]
    assert len(column(ent["world/points/sampled"], "Points3D:class_ids")) == 3
    assert RrdReader(str(out)).blueprints() == []  # saved without a layout here
    with_layout = book.save(tmp_path / "l.rrd", blueprint=overview())
    (bp,) = RrdReader(str(with_layout)).blueprints()
    assert bp.application_id == "ffinit"  # the stock viewer opens it with the layout
    with pytest.raises(ConfigError, match="s.rrd"):
        book.save(out)
    book.save(out, force=True)
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_tracks_stage_logs_the_tracked_pixels_per_keyframe():
    from ffinit_core.features.klt import Tracks

    pixels = np.zeros((4, 3, 2))
    pixels[:, :, 0] = np.arange(4)[:, None] * 10.0
    valid = np.array([[1, 1, 1], [1, 1, 0], [1, 0, 0], [1, 1, 1]], bool)
    stages = fake_attempt(n_kf=3)
    stages.insert(7, ("tracks", Tracks(pixels, valid)))
    ent = run_sink([stages])
    for i, expect in enumerate(([0, 10, 20, 30], [0, 10, 30], [0, 30])):
        got = column(ent[f"world/keyframes/estimate/kf{i}/image/tracks"], "Points2D:positions")[0]
        # model-grid pixels at the display scale (those of the logged image)
        assert [p[0] for p in got] == [IMAGE_SCALE * x for x in expect]


def test_book_keeps_heavy_data_of_the_newest_attempts_only(tmp_path):
    """keep_heavy=3 of 10 attempts: point clouds and images of attempts 7-9 only, everything
    else (parameters, outcome, gravity, grid) of all 10."""
    book = RecordingBook(keep_heavy=3, max_ops=None)
    run_sink([fake_attempt(seed=k) for k in range(10)], book=book)
    ent = read_rrd(book.save(tmp_path / "h.rrd"))
    assert len(column(ent["diagnostics/params"], "params_json")) == 10
    assert len(column(ent["diagnostics/failure"], "TextLog:text")) == 10
    assert len(column(ent["world/scale_grid"], "LineStrips3D:strips")) == 10
    for path in ("world/points/all", "world/points/sampled", "world/keyframes/estimate/kf1/image"):
        timed = [b for b in ent[path] if "attempt" in b.schema.names]  # not the static setup
        assert sorted(a for b in timed for a in b.column("attempt").to_pylist()) == [7, 8, 9]
    assert book.dropped == 0


def test_book_drops_the_oldest_attempts_beyond_max_ops(tmp_path):
    def ops(n: int) -> int:
        book = RecordingBook(max_ops=None)
        run_sink([fake_attempt(seed=k) for k in range(n)], book=book)
        return sum(1 for op in book.snapshot() if not op.static)

    per_attempt = ops(2) - ops(1)  # a later attempt (the first logs the frustum sizes too)
    book = RecordingBook(keep_heavy=None, max_ops=int(3.5 * per_attempt))
    run_sink([fake_attempt(seed=k) for k in range(10)], book=book)
    assert book.dropped == 7
    ent = read_rrd(book.save(tmp_path / "d.rrd"))
    params = column(ent["diagnostics/params"], "params_json")
    assert [json.loads(p[0])["K"] for p in params] == [107, 108, 109]  # the newest three
    assert "world" in ent  # the static setup always stays
    assert column(ent["world/keyframes/estimate/kf0"], "Pinhole:resolution") == [[SHOWN]]
