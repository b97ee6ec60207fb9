"""The viser panel driven in-process: handle values -> worker -> attempt -> Rerun log."""

from __future__ import annotations

import json
import time

import pytest
import viser

from app.overview import counts, run_overview, strip_html
from app.panel_html import status_html
from app.recording import RecordingBook, column, new_stream, read_rrd
from app.rerun_sink import RerunSink
from app.viser_panel import VizPanel
from app.worker import LatestWorker, Request, run_request
from ffinit_core.session import InitializerSession

try:
    from tests.test_app_fakes import fake_initialize, fake_sequence
except ImportError:  # pragma: no cover
    from test_app_fakes import fake_initialize, fake_sequence


@pytest.fixture
def panel():
    seq = fake_sequence()
    book = RecordingBook()
    sink = RerunSink(new_stream(book.recording_id), sequence=seq, book=book)
    session = InitializerSession(seq, initialize=fake_initialize, make_model=lambda *a: None)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    p = VizPanel(server, session, sink=sink, book=book, overview=False, auto_run=True)
    yield p
    p.close()
    server.stop()


def test_handle_change_runs_attempt_with_new_params(panel, tmp_path):
    panel.h_grid_n.value = 4
    panel.h_keyframes.value = 3
    assert panel.wait_idle(20)
    last = panel.history.current
    assert last.params["grid"] == 4 and last.params["keyframes"] == 3
    assert last.result.success
    assert 'data-outcome="success"' in panel.h_status.content
    # the scene shows the new attempt: 3 estimate and 3 truth frusta, the grid, 3 arrows
    frusta = [n for n in panel._nodes if "/keyframes/" in n]
    assert len(frusta) == 6
    assert {"/attempt/gravity/linear", "/attempt/gravity/refined", "/attempt/gravity/truth"} <= set(
        panel._nodes
    )
    # Run with auto-run off: only the button starts the attempt, with the handles' values
    panel.h_auto.value = False
    n_before = panel.history.count
    panel.h_K.value = 20  # the fake fails like too few samples below K = 30
    assert panel.wait_idle(20) and panel.history.count == n_before
    panel.h_run.value = True  # a click
    assert panel.wait_idle(20)
    last = panel.history.current
    assert last.params["K"] == 20 and last.result.failure.reason == "obs.few_samples"
    assert "obs.few_samples" in panel.h_status.content and "FAILED" in panel.h_status.content
    ent = read_rrd(panel.save(tmp_path / "p.rrd"))
    params = [json.loads(p[0]) for p in column(ent["diagnostics/params"], "params_json")]
    assert params[-1]["K"] == 20 and params[-1]["grid"] == 4


def test_fifty_rapid_changes_last_applied_none_lost(panel, tmp_path):
    """50 window moves as fast as a drag: the last is applied, every one is in the request
    log exactly once (ran or dropped as stale), every attempt that ran is logged."""
    assert panel.wait_idle(20)
    n = int(panel.h_window.max) + 1
    moves = [k % n for k in range(1, 51)]
    for w in moves:
        panel.h_window.value = w
    assert panel.wait_idle(60)
    assert panel.history.current.window_index == moves[-1]
    ent = read_rrd(panel.save(tmp_path / "r.rrd"))
    batches = ent["diagnostics/requests"]
    rid = column(batches, "request_id")
    status = column(batches, "status")
    windows = [json.loads(p[0])["window_index"] for p in column(batches, "params_json")]
    by_id = {r[0]: (s[0], w) for r, s, w in zip(rid, status, windows, strict=True)}
    # every request (the 50 moves) is in the log exactly once
    assert len(rid) == len(by_id) == 50
    assert [w for _, (_, w) in sorted(by_id.items())] == moves
    assert by_id[max(by_id)] == ("ran", moves[-1])
    ran = sorted(w for s, w in by_id.values() if s == "ran")
    attempted = [json.loads(p[0])["window_index"]
                 for p in column(ent["diagnostics/params"], "params_json")]  # fmt: skip
    assert ran == sorted(attempted)  # every attempt that ran is logged with its params
    assert panel.worker.ran + panel.worker.dropped == 50


def test_a_number_field_is_read_once_typing_pauses(panel):
    """Typing in a number field sends every keystroke (viser's text input); the field is
    read TYPING_S after the last one: 50 keystrokes of a seed make one attempt with the last
    value, and a half-typed entry is never read."""
    assert panel.wait_idle(20)
    before = panel.history.count
    for k in range(1, 51):
        panel.h_seed.value = str(k)
    time.sleep(0.2)
    assert panel.history.count == before and panel._typing  # still typing
    assert panel.wait_idle(60)
    assert panel.history.count == before + 1
    assert panel.history.current.params["seed"] == 50


def test_exception_in_attempt_is_shown_and_app_keeps_running():
    seq = fake_sequence()

    def boom(*args, **kwargs):
        raise RuntimeError("emulator exploded")

    session = InitializerSession(seq, initialize=boom, make_model=lambda *a: None)
    out = run_request(session, 3, {})
    assert out.result is None and "emulator exploded" in out.error
    assert "emulator exploded" in status_html(out)
    session._initialize = fake_initialize
    assert run_request(session, 3, {}).result.success


def test_worker_latest_request_wins():
    seen, dropped = [], []
    import threading

    gate, started = threading.Event(), threading.Event()

    def handle(req):
        started.set()
        gate.wait(5)
        seen.append(req.request_id)

    w = LatestWorker(handle, on_dropped=lambda r: dropped.append(r.request_id))
    w.submit(Request(1, 0, {}))
    assert started.wait(5)  # request 1 is running and blocked (no sleep-based guess)
    for k in range(2, 7):
        w.submit(Request(k, 0, {}))
    gate.set()
    assert w.wait_idle(5)
    w.stop()
    assert seen == [1, 6] and dropped == [2, 3, 4, 5]


def test_overview_counts_agree_with_one_by_one():
    seq = fake_sequence()
    session = InitializerSession(seq, initialize=fake_initialize, make_model=lambda *a: None)
    params = {"K": 20}
    entries = run_overview(session, params)
    ends = session.attempt_times(session.config(params).window.window_s)
    assert len(entries) == len(ends) == 50  # 3 s at 20 Hz, the first 0.5 s have no window
    singles = [run_request(session, i, params).result for i in range(len(ends))]
    outcome = ["success" if r.success else r.failure.category for r in singles]
    c = counts(entries)
    assert c["obs"] == outcome.count("obs") == 50 and sum(c.values()) == 50


def test_compare_runs_every_registered_method_on_the_same_window(panel, tmp_path):
    from ffinit_core.methods import method_names

    methods = method_names()  # ff, sc, dongsi, lc, dep_ab, dep_const
    panel.h_window.value = 7
    assert panel.wait_idle(20)
    panel.h_compare.value = True
    assert panel.wait_idle(20)
    out = panel.history.current
    assert sorted(out.compare) == sorted(methods) and len(methods) == 6
    assert {r.t_new_ns for r in out.compare.values()} == {out.t_new_ns}
    assert {r.method for r in out.compare.values()} == set(methods)
    assert {f"/attempt/compare/{m}" for m in methods} <= set(panel._nodes)
    table = panel.h_compare_table.content
    for m in methods:
        # outcome, gravity, velocity, scale, total time (the fake's refined errors), no
        # failing check
        row = table.split(f"<tr data-method='{m}'>", 1)[1].split("</tr>", 1)[0]
        cells = [c.split(">", 1)[1] for c in row.split("</td>")[:-1]]
        assert cells == [m, "success", "1.16 °", "0.02 m/s", "0.4 %", "15 ms", ""], cells
    ent = read_rrd(panel.save(tmp_path / "c.rrd"))
    for m in methods:
        assert len(column(ent[f"world/compare/{m}"], "Arrows3D:vectors")[0]) == 1
        assert column(ent[f"diagnostics/compare/{m}/gravity_deg"], "Scalars:scalars")[0] == [1.16]


def test_saving_while_attempts_run_holds_only_whole_attempts(tmp_path):
    import threading

    seq = fake_sequence()
    book = RecordingBook()
    sink = RerunSink(new_stream(book.recording_id), sequence=seq, book=book)

    def slow(*args, **kwargs):
        time.sleep(0.02)  # the attempt is "running" while saves happen
        return fake_initialize(*args, **kwargs)

    session = InitializerSession(seq, initialize=slow, make_model=lambda *a: None)
    stop = threading.Event()

    def attempts():
        for i in range(30):
            run_request(session, i, {"seed": i}, sink=sink, attempt=i)
        stop.set()

    t = threading.Thread(target=attempts)
    t.start()
    saves = []
    while not stop.is_set():
        saves.append(book.save(tmp_path / f"s{len(saves)}.rrd"))
    t.join()
    saves.append(book.save(tmp_path / "final.rrd"))
    assert len(saves) >= 3
    for path in saves:
        ent = read_rrd(path)
        params = column(ent.get("diagnostics/params", []), "params_json")
        results = column(ent.get("diagnostics/failure", []), "TextLog:text")
        seeds = [json.loads(p[0])["seed"] for p in params]
        assert seeds == list(range(len(seeds)))  # a prefix of the attempts, in order
        assert len(results) == len(params)  # every attempt in the file is complete
    assert len(seeds) == 30  # the last save holds them all


def test_window_length_change_keeps_the_time_not_the_index(panel):
    # 3 s at 20 Hz: 50 windows of 0.5 s (frames 10..59), 40 of 1.0 s (frames 20..59)
    frames = fake_sequence().frames.t_ns
    assert panel.h_window.max == 49
    panel.h_window.value = 45  # frame 55 (t = 2.75 s)
    assert panel.wait_idle(20)
    assert panel.history.current.t_new_ns == frames[55]
    panel.h_window_s.value = 1.0
    assert panel.wait_idle(20)
    assert panel.h_window.max == 39 and panel.h_window.value == 35  # the same frame 55
    last = panel.history.current
    assert last.params["window"] == 1.0 and last.window_index == 35
    assert last.t_new_ns == frames[55]
    # a time no 1.0 s window ends at goes to the nearest that does (the first, frame 20)
    panel.h_window_s.value = 0.5
    assert panel.wait_idle(20)
    panel.h_window.value = 2  # frame 12
    assert panel.wait_idle(20)
    panel.h_window_s.value = 1.0
    assert panel.wait_idle(20)
    assert panel.h_window.value == 0 and panel.history.current.t_new_ns == frames[20]
    # and back: the time the user chose (frame 12), not the one the longer window forced
    # (issue 30: window 40, 100000 -> clamped to 10 s, back to 0.5 s landed on t = 10 s)
    panel.h_window_s.value = 0.5
    assert panel.wait_idle(20)
    assert panel.h_window.value == 2 and panel.history.current.t_new_ns == frames[12]
    panel.h_window_s.value = "1e5"  # clamped to 10 s: longer than the sequence
    assert panel.wait_idle(20)
    assert "set to 10" in panel.h_input_note.content
    panel.h_window_s.value = "0.5"
    assert panel.wait_idle(20)
    assert panel.h_window.value == 2 and panel.history.current.t_new_ns == frames[12]


def test_overview_in_the_panel_lists_failures_and_jumps(tmp_path):
    seq = fake_sequence()
    session = InitializerSession(seq, initialize=fake_initialize, make_model=lambda *a: None)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    p = VizPanel(server, session, overview=True, auto_run=False, start={"K": 20})
    try:
        deadline = time.monotonic() + 30
        while p._overview is not None and not p._overview.done:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        p._draw_overview(force=True)
        assert p.overview_counts()["obs"] == 50  # K = 20 fails every window in the fake
        assert 'data-done="50"' in p.h_overview.content
        assert len(p.h_failures.options) == 51 and p.h_failures.options[8].startswith("7: obs.")
        p.h_failures.value = p.h_failures.options[8]
        assert p.h_window.value == 7
        p.h_window.value = 20
        p.jump_to_next_failure()
        assert p.h_window.value == 21
    finally:
        p.close()
        server.stop()


def test_scene_computed_once_per_attempt_and_history_bounded(panel, monkeypatch):
    import app.rerun_sink
    import app.viser_panel
    from app.scene import attempt_scene

    calls = []

    def counted(*args, **kwargs):
        calls.append(args[0].t_new_ns)
        return attempt_scene(*args, **kwargs)

    monkeypatch.setattr(app.rerun_sink, "attempt_scene", counted)
    monkeypatch.setattr(app.viser_panel, "attempt_scene", counted)
    assert panel.wait_idle(20)
    panel.history.summaries = type(panel.history.summaries)(maxlen=5)
    start = panel.history.count
    for w in range(1, 9):
        panel.h_window.value = w
        assert panel.wait_idle(20)
    ran = panel.history.count - start
    assert ran == 8 and len(calls) == 8  # one scene per attempt, for both views
    assert panel.history.scene is panel.sink.scene_for(panel.history.current.attempt)
    # the viser scene shows that object: 5 frusta each (keyframes default) + 3 gravity arrows
    assert sum("/keyframes/estimate/" in n for n in panel._nodes) == panel.history.scene.n_keyframes
    assert panel.history.current.records == {}  # no stage records kept
    assert [s.window_index for s in panel.history.summaries] == [4, 5, 6, 7, 8]
    assert all(s.outcome == "success" and s.reason == "ok" for s in panel.history.summaries)


def test_why_button_explains_the_window(panel):
    """The fake fails below K = 30 (too few samples): "why?" re-runs the window with each
    ingredient ideal on the worker thread, and the table under the status names the samples
    (the most samples the option table allows succeed)."""
    panel.h_auto.value = False
    panel.h_K.value = 20
    panel.h_run.value = True
    assert panel.wait_idle(20)
    assert panel.history.current.result.failure.reason == "obs.few_samples"
    before = panel._attempts
    panel.h_why.value = True  # a click
    assert panel.wait_idle(60)
    e = panel.why.explanation
    assert e is not None, panel.why.error
    assert e.original.reason == "obs.few_samples" and e.cause == "samples", e.table()
    assert 'data-cause="samples"' in panel.h_why_table.content
    assert "why?" in panel.h_why_table.content
    # the block names the attempt it explains (the one the status shows)
    shown = panel.history.current
    assert f'data-attempt="{shown.attempt}" data-window="{shown.window_index}"' in (
        panel.h_why_table.content
    )
    assert 'data-stale="0"' in panel.h_why_table.content
    # every substituted attempt is an attempt of the why timeline, titled with its label;
    # none took an attempt number (the viewer's attempt cursor stays on the shown one)
    assert panel._attempts == before and panel.sink.why_count == len(e.trials) > 0
    assert panel.sink._head.endswith(f"with {e.trials[-1].label}")
    assert f"attempt {shown.attempt}" in panel.sink._head
    # and the verdict goes into the overview strip's tooltip of that window
    from app.overview import entry_of

    k = panel.history.current.window_index
    assert panel._verdicts[k] == f"why? {e.verdict}"
    entry = entry_of(k, 0, panel.history.current.result)
    assert f"why? {e.verdict}" in strip_html([entry], k + 1, notes=panel._verdicts).replace(
        "&#x27;", "'"
    )
    # any change greys it at once (here a control), with the reason
    panel.h_K.value = 25
    assert 'data-stale="1"' in panel.h_why_table.content
    assert "stale" in panel.h_why_table.content
    panel.h_run.value = True
    assert panel.wait_idle(20)
    assert 'data-stale="1"' in panel.h_why_table.content
