"""A panel that cannot freeze: bounded controls, Cancel, the overview after a method switch,
the moment kept (jump list, plain units, absolute save path).

Truth: the option table's ranges, the fake sequence's frame times, the pipeline's own
cancellation outcome on a deliberately slow real attempt.
"""

from __future__ import annotations

import threading
import time

import pytest
import viser

from app.controls import ADJUSTED, CONTROLS, INVALID, clamp, parse
from app.evidence import fmt, fmt_ms
from app.overview import config_id
from app.viser_panel import NO_JUMP, VizPanel
from app.worker import LatestWorker, Request
from ffinit_core.options import OPTIONS
from ffinit_core.session import InitializerSession

try:
    from tests.test_app_fakes import fake_initialize, fake_sequence
except ImportError:  # pragma: no cover
    from test_app_fakes import fake_initialize, fake_sequence


def make_panel(initialize=fake_initialize, seq=None, **kw):
    seq = seq or fake_sequence()
    session = InitializerSession(seq, initialize=initialize, make_model=lambda *a: None)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    return VizPanel(server, session, **{"overview": False, **kw}), server


@pytest.fixture
def panel():
    p, server = make_panel()
    yield p
    p.close()
    server.stop()


NUMERIC = [n for n in CONTROLS if OPTIONS[n].kind in (int, float)]


@pytest.mark.parametrize("name", NUMERIC)
def test_every_number_is_held_to_its_range_with_a_message(panel, name):
    spec = OPTIONS[name]
    handle = panel._controls[name]
    assert panel.wait_idle(20)
    hi = spec.hi if spec.hi is not None else None
    cases = [(spec.lo - 5 if spec.lo is not None else None, "low"), ((hi or 0) * 50 + 7, "high")]
    for value, side in cases:
        if value is None or (side == "high" and hi is None):
            continue
        handle.value = str(value)  # typed into its text field
        assert panel.wait_idle(20)
        got = float(handle.value)  # the field shows the value it was set to
        spec.check(got)  # within the table's range now
        lo_ok = spec.lo is None or got >= spec.lo
        assert lo_ok and (hi is None or got <= hi)
        if side == "high":
            assert got == hi
        else:  # the lower bound, or one step inside an open one
            assert got == pytest.approx(spec.lo + (spec.step or 1e-6) if spec.lo_open else spec.lo)
        note = panel.h_input_note.content
        assert name in note and "outside" in note and "set to" in note, note
        # the attempt ran with the value the control shows
        assert panel.history.current.params[name] == pytest.approx(got)


def test_typed_numbers_are_read_as_numbers():
    """Issue 30's entries: viser's number inputs read 1e3 as 13 and 1.5 as 1; the text
    fields are read here (Python's float: the number as written)."""
    K, seed, thr = OPTIONS["K"], OPTIONS["seed"], OPTIONS["ransac_threshold"]
    assert parse(K, "1e3", 100) == (1000, "", "")
    assert parse(K, " 40 ", 100) == (40, "", "")
    assert parse(thr, "1e-3", 0.03) == (0.001, "", "")
    assert parse(K, "1.5", 100) == (2, "K = 1.5 is not an integer: rounded to 2", ADJUSTED)
    assert parse(OPTIONS["grid"], "2.5", 3)[:2] == (3, "grid = 2.5 is not an integer: rounded to 3")
    for junk in ("abc", "", "nan", "1e", "inf"):
        value, note, kind = parse(K, junk, 100)
        assert (value, kind) == (100, INVALID) and "is not a number: kept 100" in note, junk
    # rounded and then clamped: both said
    value, note, kind = parse(K, "2500.7", 100)
    assert value == 2000 and "rounded to 2501" in note and "set to 2000" in note
    # an integer option's range in plain digits (was "2.15e+9")
    value, note, _ = parse(seed, "1e12", 0)
    assert value == seed.hi and str(int(seed.hi)) in note and "e+" not in note.split(":")[-1]


def test_an_invalid_entry_is_a_red_note_that_keeps_the_value(panel):
    assert panel.wait_idle(20)
    before = panel.history.count
    panel.h_K.value = "abc"
    assert panel.wait_idle(20)
    assert panel.history.count == before  # nothing ran
    assert panel.params()["K"] == 100 and 'data-kind="invalid"' in panel.h_input_note.content
    assert "#b71c1c" in panel.h_input_note.content  # red
    panel.h_K.value = "1e3"
    assert panel.wait_idle(20)
    assert panel.history.current.params["K"] == 1000
    assert 'data-kind=""' in panel.h_input_note.content
    panel.h_K.value = "1.5"
    assert panel.wait_idle(20)
    assert panel.history.current.params["K"] == 2 and panel.h_K.value == "2"
    assert "rounded to 2" in panel.h_input_note.content


def test_integer_fields_round_and_junk_goes_back():
    spec = OPTIONS["K"]
    assert clamp(spec, 12.4, 100) == (12, "K = 12.4 is outside an integer in [1, 2000]: set to 12")
    value, note = clamp(spec, None, 100)
    assert value == 100 and "kept 100" in note
    value, note = clamp(OPTIONS["ransac_threshold"], 0.0, 0.03)
    assert value == pytest.approx(0.001) and "(0, 1]" in note
    assert clamp(OPTIONS["window"], 0.05, 0.5)[0] == 0.1
    assert clamp(spec, 100000, 100)[0] == 2000  # the K: the field and the table agree


def test_plain_units():
    assert fmt_ms(1030.4) == "1030 ms" and fmt_ms(2.24) == "2.2 ms" and fmt_ms(None) == "–"
    assert fmt(0.58376, "px") == "0.584 px" and fmt(37.86, "°") == "37.9 °"
    assert (
        fmt(1e8) == "1e+8"
        and fmt(1.5e-5) == "1.5e-5"
        and fmt(400.0) == "400"
        and fmt(-0.0289) == "-0.0289"
    )


def test_jump_list_resets_after_a_jump():
    p, server = make_panel(overview=True, auto_run=False, start={"K": 20})
    try:
        deadline = time.monotonic() + 30
        while not p._overview.done:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        p._draw_overview(force=True)
        p.h_failures.value = p.h_failures.options[5]
        assert p.h_window.value == 4 and p.h_failures.value == NO_JUMP
        p.h_failures.value = p.h_failures.options[5]  # the same failure again still jumps
        p.h_window.value = 9
        p.h_failures.value = p.h_failures.options[5]
        assert p.h_window.value == 4
    finally:
        p.close()
        server.stop()


def test_saved_path_is_absolute_and_in_the_user_data_folder(panel, tmp_path, monkeypatch):
    """Save recording without --record / --record-dir writes to the user data folder
    ($XDG_DATA_HOME/ffinit/recordings), never the working folder, and says where."""
    from app.recording import RecordingBook

    panel.book = RecordingBook()
    work, data = tmp_path / "work", tmp_path / "data"
    work.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.setenv("XDG_DATA_HOME", str(data))
    out = panel.save()
    assert out is not None and f"`{out.resolve()}`" in panel.h_saved.content
    assert out.resolve().parent == (data / "ffinit" / "recordings").resolve()
    assert list(work.iterdir()) == []  # no recordings/ in the working folder
    panel.record_dir = tmp_path / "mine"  # --record-dir
    assert panel.save().resolve().parent == (tmp_path / "mine").resolve()


def test_a_wake_during_a_background_step_is_not_lost():
    """The issue's stall: the old job's step returned "no more" while a new job announced
    itself (wake): the worker must go on stepping the new job."""
    gate, started = threading.Event(), threading.Event()
    calls = []
    state = {"job": 1}

    def step():
        calls.append(state["job"])
        if state["job"] == 1:
            started.set()
            gate.wait(5)
            return False  # the cancelled old job: nothing left
        return len(calls) < 6  # the new job: a few windows

    w = LatestWorker(lambda r: None, idle_step=step)
    try:
        assert started.wait(5)
        state["job"] = 2
        w.wake()  # restart_overview while the old step runs
        gate.set()
        deadline = time.monotonic() + 5
        while len(calls) < 6 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert calls == [1, 2, 2, 2, 2, 2]
    finally:
        w.stop()


def test_overview_restarts_and_completes_after_a_method_switch():
    def slow(*args, **kwargs):
        time.sleep(0.01)
        return fake_initialize(*args, **kwargs)

    p, server = make_panel(initialize=slow, overview=True, auto_run=False)
    try:
        deadline = time.monotonic() + 30
        while len(p._overview.snapshot()) < 5:  # the ff overview is under way
            assert time.monotonic() < deadline
            time.sleep(0.01)
        first = p._overview
        p.h_method.value = "sc"
        job = p._overview
        assert job is not first and first.cancelled
        while not job.done:
            assert time.monotonic() < deadline, f"stalled at {len(job.snapshot())}/{job.total}"
            time.sleep(0.02)
        entries = job.snapshot()
        assert len(entries) == job.total == 50
        assert {e.config_id for e in entries} == {config_id(job.config.to_dict())}
        assert job.config.method == "sc" and job.config_id != first.config_id
        p._draw_overview(force=True)
        assert 'data-done="50"' in p.h_overview.content
    finally:
        p.close()
        server.stop()


@pytest.mark.slow
def test_cancel_stops_a_slow_real_attempt(sim_seq):
    """A deliberately slow attempt (K = 2000 per frame, 5000 RANSAC hypotheses that never
    stop early): Cancel gives a cancelled outcome, named with the stage it stopped in."""
    seq = sim_seq(duration_s=2.0)
    session = InitializerSession(seq, base={"model": "vggt"})
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    slow = {"K": 2000, "ransac_iterations": 5000, "ransac_threshold": 0.001}
    p = VizPanel(server, session, overview=False, auto_run=False, start=slow)
    try:
        p.request_run()
        deadline = time.monotonic() + 60
        while "stage ransac" not in p.running_text():
            assert time.monotonic() < deadline, p.running_text()
            time.sleep(0.02)
        assert 'data-running="1"' in p.h_status.content or p.running_text()
        assert p.cancel()
        assert p.wait_idle(10)
        out = p.history.current
        f = out.result.failure
        assert f.category == "cancelled" and "cancelled by the user during ransac" in f.message
        assert 'data-outcome="cancelled"' in p.h_status.content
        assert "CANCELLED" in p.h_status.content
        assert 0 < len(out.result.traces["ransac"])  # it stopped inside the loop
    finally:
        p.close()
        server.stop()


def test_the_status_says_what_runs_and_what_waits():
    release = threading.Event()

    def blocked(*args, **kwargs):
        release.wait(10)
        return fake_initialize(*args, **kwargs)

    p, server = make_panel(initialize=blocked, auto_run=False)
    try:
        p.request_run()
        deadline = time.monotonic() + 10
        while p._running is None:
            assert time.monotonic() < deadline
            time.sleep(0.01)
        p.request_run()  # waits behind the running one
        time.sleep(3 * 0.25)
        text = p.h_status.content
        assert "running attempt 0 · stage" in text and "1 queued" in text
        assert 'data-running="1"' in text and 'data-queued="1"' in text
        release.set()
        assert p.wait_idle(10)
        time.sleep(2 * 0.25)
        assert 'data-running="0"' in p.h_status.content and ">idle<" in p.h_status.content
        assert p.history.count == 2
    finally:
        p.close()
        server.stop()


def test_requests_are_not_left_behind_a_running_overview_step():
    """A user's request interrupts the overview step that runs (it is run again later)."""
    started, entered = threading.Event(), []

    def slow(sequence, t_new_ns, config, model=None, observers=(), cancel=None):
        if cancel is not None and not observers:  # an overview step (no observers)
            entered.append(t_new_ns)
            started.set()
            deadline = time.monotonic() + 10
            while not cancel.cancelled and time.monotonic() < deadline:
                time.sleep(0.005)
        return fake_initialize(sequence, t_new_ns, config, model, observers, cancel)

    p, server = make_panel(initialize=slow, overview=True, auto_run=False)
    try:
        assert started.wait(10)
        t0 = time.monotonic()
        p.request_run()
        assert p.wait_idle(5)
        assert time.monotonic() - t0 < 2.0  # not the 10 s the overview step would take
        assert p.history.count == 1 and p.history.current.result.success
        assert len(p._overview.snapshot()) == 0  # the interrupted window was not recorded
    finally:
        p.close()
        server.stop()


def test_request_constructor_kept():
    assert Request(1, 0, {}).compare is False
