"""Issue 30's contract of the Rerun stream, read back from the stream itself: an attempt's
data reaches the viewer all at once (nothing before its end); why?'s substitutions live on
the ``why`` timeline and never touch the ``attempt`` timeline the viewer follows; what an
entity already shows is not sent again; the point cloud is bounded; every keyframe image
has its Pinhole even when the attempt stops before its result; the layout follows the
keyframe count. Truth: the hand-made attempts of test_app_fakes and the stream's bytes."""

from __future__ import annotations

from app.recording import column, new_stream, read_rrd_bytes
from app.rerun_sink import RerunSink

try:
    from tests.test_app_fakes import fake_attempt, fake_grid, fake_sequence
except ImportError:  # pragma: no cover
    from test_app_fakes import fake_attempt, fake_grid, fake_sequence


def _sink(**kw):
    rec = new_stream()
    mem = rec.memory_recording()
    sink = RerunSink(rec, sequence=fake_sequence(), grid=fake_grid(), **kw)
    return rec, mem, sink


def _run(sink, stages, attempt=0, why=None):
    t = stages[-1][1].t_new_ns
    if why is None:
        sink.begin_attempt(attempt, t, {"window_index": 3})
    else:
        sink.begin_why(attempt, t, {"window_index": 3}, why)
    for stage, record in stages:
        sink.on_stage(stage, record)
    sink.end_attempt()


def _read(rec, mem):
    rec.flush()
    return read_rrd_bytes(mem.drain_as_bytes())


def _indices(batches, timeline):
    return sorted(v for b in batches if timeline in b.schema.names
                  for v in b.column(timeline).to_pylist())  # fmt: skip


def test_nothing_of_an_attempt_reaches_the_viewer_before_its_end():
    rec, mem, sink = _sink()
    stages = fake_attempt()
    sink.begin_attempt(0, stages[-1][1].t_new_ns, {"window_index": 3})
    for stage, record in stages:
        sink.on_stage(stage, record)
    before = _read(rec, mem)
    # only static setup (view coordinates, annotation context, the Pinholes) went out
    assert all(not _indices(b, "attempt") for b in before.values()), sorted(before)
    sink.end_attempt()
    after = _read(rec, mem)
    for path in ("diagnostics/attempt", "diagnostics/checks", "world/points/sampled",
                 "world/keyframes/estimate/kf2/image"):  # fmt: skip
        assert set(_indices(after[path], "attempt")) == {0}, path


def test_why_substitutions_are_on_their_own_timeline():
    rec, mem, sink = _sink()
    _run(sink, fake_attempt(), attempt=4)
    _run(sink, fake_attempt(seed=1), attempt=4, why="the true biases")
    _run(sink, fake_attempt(seed=2), attempt=4, why="the perfect model")
    ent = _read(rec, mem)
    titles = ent["diagnostics/attempt"]
    assert _indices(titles, "attempt") == [4]  # the cursor the viewer follows stays on 4
    assert _indices(titles, "why") == [0, 1]
    texts = [t for b in titles if "why" in b.schema.names
             for t in b.column("TextDocument:text").to_pylist()]  # fmt: skip
    assert "why 0 · attempt 4 · window 3 · t = 2.00 s · with the true biases" in texts[0][0]
    # a why row never carries an attempt index (nor the sensor time the overview plots)
    for batches in ent.values():
        for b in batches:
            if "why" in b.schema.names:
                assert "attempt" not in b.schema.names and "sensor_time" not in b.schema.names
    assert sink.attempt == 4 and sink.why_count == 2


def test_what_an_entity_shows_is_not_sent_again_and_stays():
    """The same window again (a parameter change): its images are not sent again, and not
    emptied either (the viewer keeps showing them); other pixels are sent."""
    rec, mem, sink = _sink()
    same = fake_attempt(seed=0)
    _run(sink, same, attempt=0)
    _run(sink, fake_attempt(seed=0), attempt=1)
    _run(sink, fake_attempt(seed=3), attempt=2)  # other pixels
    ent = _read(rec, mem)
    image = ent["world/keyframes/estimate/kf1/image"]
    assert _indices(image, "attempt") == [0, 2]
    blobs = column(image, "EncodedImage:blob")
    assert all(len(b) == 1 and b[0] for b in blobs)  # never logged empty
    # a frustum keeps its size unless it changes
    poses = [b for b in ent["world/keyframes/estimate/kf0"]
             if "Transform3D:translation" in b.schema.names]  # fmt: skip
    assert _indices(poses, "attempt") == [0, 1, 2]  # the pose every attempt ...
    sizes = [
        b
        for b in ent["world/keyframes/estimate/kf0"]
        if "Pinhole:image_plane_distance" in b.schema.names and "attempt" in b.schema.names
    ]
    assert _indices(sizes, "attempt") == [0]  # ... the frustum size once  # fmt: skip


def test_the_point_cloud_is_bounded_and_spread_over_every_keyframe():
    rec, mem, sink = _sink(max_points=50)
    _run(sink, fake_attempt(n_kf=5))  # 5 x 47 = 235 points at stride 8
    ent = _read(rec, mem)
    pts = column(ent["world/points/all"], "Points3D:positions")[0]
    cols = column(ent["world/points/all"], "Points3D:colors")[0]
    assert len(pts) == 50
    assert len(set(cols)) == 5  # every keyframe keeps points (its colour is there)


def test_every_image_has_its_pinhole_even_without_a_result():
    """Issue 30: 30 keyframes, cancelled before the result: 'requires a pinhole ancestor'
    for kf10..kf19/image (their Pinholes were logged with the frusta, at the result)."""
    rec, mem, sink = _sink()
    stages = fake_attempt(n_kf=12)
    window = dict(stages)["window"]
    sink.begin_attempt(0, window.t_new_ns, {})
    sink.on_stage("window", window)  # then cancelled: no result
    sink.end_attempt()
    ent = _read(rec, mem)
    for i in range(12):
        assert f"world/keyframes/estimate/kf{i}/image" in ent
        res = column(ent[f"world/keyframes/estimate/kf{i}"], "Pinhole:resolution")
        assert res, i


def test_the_layout_follows_the_keyframe_count():
    from layouts.blueprints import overview

    sent = []

    def layout(n):
        sent.append(n)
        return overview(num_keyframes=n)

    rec, mem, sink = _sink(layout=layout)
    _run(sink, fake_attempt(n_kf=5), attempt=0)
    _run(sink, fake_attempt(n_kf=7), attempt=1)
    _run(sink, fake_attempt(n_kf=7, seed=1), attempt=2)
    _run(sink, fake_attempt(n_kf=9), attempt=3, why="twice the keyframes")  # not for why
    _run(sink, fake_attempt(n_kf=5), attempt=4)
    assert sent == [7, 5]


def test_the_book_is_bounded_by_bytes_too():
    """An attempt's payload (its Arrow bytes) counts: a max_bytes of 2.5 attempts keeps the
    newest two, whatever their op count."""
    from app.recording import RecordingBook, payload_bytes

    one = RecordingBook(keep_heavy=None, max_ops=None, max_bytes=None)
    rec, mem, sink = _sink(book=one)
    _run(sink, fake_attempt(seed=0))
    per = sum(payload_bytes(op) for op in one.snapshot() if not op.static)
    assert per == one.nbytes > 10_000  # the images and point clouds weigh
    book = RecordingBook(keep_heavy=None, max_ops=None, max_bytes=int(2.5 * per))
    rec, mem, sink = _sink(book=book)
    for k in range(6):
        _run(sink, fake_attempt(seed=k), attempt=k)
    assert book.dropped == 4 and book.nbytes <= 2.5 * per
    kept = {v for op in book.snapshot() for name, _, v in op.times if name == "attempt"}
    assert kept == {4, 5}
