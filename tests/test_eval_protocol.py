"""The evaluation protocol on constructed attempt outcomes with known answers.

A scripted source gives, per method, a known sequence of failures and successes, so SR,
T_tot, failure counts, resuming and --jobs can be checked against numbers worked out by hand.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from ffinit_core.eval.figures import write_figures
from ffinit_core.eval.protocol import (
    SegmentOutcome,
    record_from_result,
    run_segment,
    split_segments,
    summarize_segment,
)
from ffinit_core.eval.report import read_segments, summarize_method, write_tables
from ffinit_core.eval.runner import run_protocol
from ffinit_core.eval.store import AttemptLog, read_attempts
from ffinit_core.init.records import Failure, InitResult

NS = 1_000_000_000
FRAME_NS = 50_000_000  # 20 Hz
T0 = 1_000 * NS


def _result(method: str, t_new: int, ok: bool, cat: str = "", seg: int = 0) -> InitResult:
    failure = None if ok else Failure(cat, f"{cat}.scripted", f"{cat} failure", 1.0, 2.0)
    errors = {}
    if ok:
        errors = {
            "gravity_deg_linear": 1.0 + seg,
            "gravity_deg_refined": 0.5 + seg,
            "velocity_mps_linear": 0.1,
            "velocity_mps_refined": 0.05,
            "scale_pct_linear": -4.0,
            "scale_pct_refined": 2.0,
        }
    return InitResult(
        seq="s",
        t_new_ns=t_new,
        t_new_s=(t_new - T0) / NS,
        method=method,
        model="stub",
        success=ok,
        failure=failure,
        errors=errors,
        timing_ms={"linear": 2.0, "refine": 3.0, "total": 5.0},
    )


CALLS = {"n": 0, "interrupt_at": None}


class ScriptedSource:
    """25.05 s at 20 Hz -> segments [0,10), [10,20), [20,25.05]; per-method scripts:

    ff: first attempt succeeds. sc: obs, obs, lin, success. dongsi: segment 0 only nl
    failures; other segments: the attempt raises RuntimeError, then success.
    """

    def __init__(self, interrupt_at: int | None = None):
        self.interrupt_at = interrupt_at

    def window_s(self, seq: str) -> float:
        return 0.5

    def frame_times(self, seq: str) -> np.ndarray:
        return T0 + FRAME_NS * np.arange(502, dtype=np.int64)

    def params(self) -> dict:
        return {"source": "scripted"}

    def attempt_fn(self, seq: str, method: str, observers=()):
        def attempt(t_new: int) -> InitResult:
            CALLS["n"] += 1
            if self.interrupt_at is not None and CALLS["n"] >= self.interrupt_at:
                raise KeyboardInterrupt
            rel = t_new - T0
            seg = int(rel // (10 * NS))
            k = int((rel - seg * 10 * NS - NS // 2) // FRAME_NS)  # attempt index in segment
            if method == "ff":
                return _result(method, t_new, True, seg=seg)
            if method == "sc":
                return _result(method, t_new, k >= 3, ["obs", "obs", "lin"][min(k, 2)], seg)
            if seg == 0:
                return _result(method, t_new, False, "nl", seg)
            if k == 0:
                raise RuntimeError("scripted crash\nwith two lines")
            return _result(method, t_new, True, seg=seg)

        return attempt


METHODS = ["ff", "sc", "dongsi"]


def test_segments_follow_the_paper_split():
    # 141 s (TUM-VI room1) -> 14 segments of 10 s; the 1 s remainder is dropped.
    t = T0 + FRAME_NS * np.arange(int(141 / 0.05) + 1, dtype=np.int64)
    segs = split_segments(t, 10.0, 0.5)
    assert len(segs) == 14
    assert segs[0].attempt_t_ns[0] == T0 + NS // 2  # first attempt at start + L
    assert segs[3].attempt_t_ns[0] == T0 + 30 * NS + NS // 2
    assert len(segs[0].attempt_t_ns) == 190  # 0.5 .. 9.95 s
    # 25.05 s: the 5.05 s remainder is at least half a segment and is kept
    segs = split_segments(ScriptedSource().frame_times("s"), 10.0, 0.5)
    assert [len(s.attempt_t_ns) for s in segs] == [190, 190, 92]
    # shorter than one segment: one segment over all of it
    assert len(split_segments(T0 + FRAME_NS * np.arange(60), 10.0, 0.5)) == 1


def test_t_tot_and_failure_counts_by_hand():
    src = ScriptedSource()
    seg = split_segments(src.frame_times("s"), 10.0, 0.5)[1]
    recs = run_segment(src.attempt_fn("s", "sc"), seg, seq="s", method="sc", window_s=0.5, t0_ns=T0)
    assert [r.success for r in recs] == [False, False, False, True]
    assert all(r.attempts_in_segment == 4 for r in recs)
    out = summarize_segment(recs, seg, t0_ns=T0, window_s=0.5)
    # success at 10.65 s, first attempt at 10.5 s: T_tot = 0.15 + 0.5
    assert out.T_tot_s == pytest.approx(0.65, abs=1e-12)
    assert out.t_new_s == pytest.approx(10.65)
    assert (out.fail_obs, out.fail_lin, out.fail_nl, out.fail_cov) == (2, 1, 0, 0)
    assert out.fail_reasons == "lin.scripted:1;obs.scripted:2"
    assert out.gravity_deg_linear == 2.0 and out.scale_pct_linear == -4.0


def test_exception_becomes_error_failure():
    src = ScriptedSource()
    seg = split_segments(src.frame_times("s"), 10.0, 0.5)[2]
    recs = run_segment(
        src.attempt_fn("s", "dongsi"), seg, seq="s", method="dongsi", window_s=0.5, t0_ns=T0
    )
    assert recs[0].category == "error" and recs[0].reason == "error.RuntimeError"
    assert recs[0].message == "scripted crash with two lines"
    assert recs[1].success and len(recs) == 2


def test_record_without_timing_uses_wall_clock():
    class Bare:
        success = False
        failure = Failure("obs", "obs.low_rotation", "rotation 6.2° < 10°", 6.2, 10.0)

    rec = record_from_result(
        Bare(), seq="s", method="ff", sweep="", segment=0, attempt=0,
        t_new_ns=T0 + NS, t0_ns=T0, window_ns=NS // 2, wall_ms=12.5,
    )  # fmt: skip
    assert rec.time_ms == 12.5 and rec.t_start_ns == T0 + NS // 2 and rec.t_new_s == 1.0
    assert rec.gravity_deg_linear is None and rec.reason == "obs.low_rotation"


def frozen_clock() -> float:
    """Attempts that raise have no timing_ms: a fixed clock makes their time 0 ms."""
    return 0.0


def _run(out: Path, src, jobs: int = 1):
    run = run_protocol(
        out, ["s"], METHODS, src, segment_s=10.0, jobs=jobs, progress=False, clock=frozen_clock
    )
    write_tables(out, run.segments, run.attempts, METHODS)
    return run


def test_sr_and_t_tot_per_method(tmp_path):
    run = _run(tmp_path, ScriptedSource())
    rows = {m: summarize_method(m, run.segments, run.attempts) for m in METHODS}
    assert rows["ff"].sr_pct == 100.0 and rows["ff"].T_tot_mean_s == pytest.approx(0.5)
    assert rows["sc"].sr_pct == 100.0 and rows["sc"].T_tot_median_s == pytest.approx(0.65)
    assert rows["dongsi"].sr_pct == pytest.approx(200.0 / 3.0)
    assert rows["dongsi"].T_tot_mean_s == pytest.approx(0.55)
    # dongsi: 190 nl failures in segment 0, one error in each of the other two
    assert rows["dongsi"].failures == {"obs": 0, "lin": 0, "nl": 190, "cov": 0, "error": 2}
    assert rows["sc"].failures["obs"] == 6 and rows["sc"].failures["lin"] == 3
    # errors: mean |error| over initialized segments; ff gravity linear 1, 2, 3 -> 2
    assert rows["ff"].gravity_deg == (pytest.approx(2.0), pytest.approx(1.5))
    assert rows["dongsi"].gravity_deg[0] == pytest.approx(2.5)  # segments 1 and 2 only
    assert rows["ff"].scale_pct == (4.0, 2.0)
    assert rows["ff"].attempt_ms == 5.0
    segs = read_segments(tmp_path / "segments.csv")
    failed = [(s.method, s.segment) for s in segs if not s.success]
    assert failed == [("dongsi", 0)]
    assert segs == run.segments
    # summary.md: one table row per method, SR as computed above
    table = [ln for ln in (tmp_path / "summary.md").read_text().splitlines()
             if ln.startswith("| Ours") or ln.startswith("| Dong-Si")]  # fmt: skip
    method_rows = table[:3]
    assert [r.split("|")[1].strip() for r in method_rows] == ["Ours (FF)", "Ours (SC)", "Dong-Si"]
    assert method_rows[2].split("|")[3].strip() == "66.7"
    assert "0.5 m ATE" in (tmp_path / "summary.md").read_text()


def test_resume_after_interrupt_gives_identical_outputs(tmp_path):
    ref = tmp_path / "ref"
    _run(ref, ScriptedSource())
    total_calls = 3 + 3 * 4 + (190 + 2 + 2)  # ff, sc, dongsi attempts
    out = tmp_path / "interrupted"
    CALLS["n"] = 0
    with pytest.raises(KeyboardInterrupt):
        # methods attempt frame by frame together: segment 0 takes 1 + 4 + 190 calls,
        # so call 200 falls inside segment 1
        _run(out, ScriptedSource(interrupt_at=200))
    done = read_attempts(out / "attempts.csv")
    assert sorted({(r.method, r.segment) for r in done}) == [("dongsi", 0), ("ff", 0), ("sc", 0)]
    # a write torn by a crash: half a row at the end of the file
    with open(out / "attempts.csv", "a") as fh:
        fh.write("s,sc,,1,0,4,1000000")
    CALLS["n"] = 0
    _run(out, ScriptedSource())
    assert CALLS["n"] == total_calls - 195  # the finished segment was not recomputed
    for name in ("attempts.csv", "segments.csv", "summary.md"):
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name


def test_partial_unit_rows_are_dropped(tmp_path):
    _run(tmp_path, ScriptedSource())
    lines = (tmp_path / "attempts.csv").read_text().splitlines(keepends=True)
    # keep header + ff (3 rows) + the first two of sc segment 0's four rows
    (tmp_path / "attempts.csv").write_text("".join(lines[:6]))
    log = AttemptLog(tmp_path / "attempts.csv")
    assert sorted(log.done) == [("s", "ff", "", 0), ("s", "ff", "", 1), ("s", "ff", "", 2)]
    assert len(read_attempts(tmp_path / "attempts.csv")) == 3


def test_jobs_give_the_same_rows(tmp_path):
    _run(tmp_path / "one", ScriptedSource(), jobs=1)
    _run(tmp_path / "two", ScriptedSource(), jobs=2)
    for name in ("attempts.csv", "segments.csv", "summary.md"):
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes()


def test_figures_are_non_empty_images(tmp_path):
    import cv2

    run = _run(tmp_path, ScriptedSource())
    paths = write_figures(tmp_path, run.segments, run.attempts, METHODS)
    assert {p.name for p in paths} == {
        "failure_sources.png", "t_tot.png", "errors.png", "runtime.png"
    }  # fmt: skip
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        img = cv2.imread(str(p))
        assert img is not None and img.shape[0] > 200 and img.shape[1] > 300
        assert float(img.std()) > 5.0  # something is drawn, not a blank canvas
    # same rows -> same bytes (no timestamp in the PNGs)
    again = write_figures(tmp_path / "again", run.segments, run.attempts, METHODS)
    assert [p.read_bytes() for p in paths] == [p.read_bytes() for p in again]


def test_segments_csv_round_trip(tmp_path):
    run = _run(tmp_path, ScriptedSource())
    with open(tmp_path / "segments.csv", newline="") as fh:
        header = next(csv.reader(fh))
    assert header == SegmentOutcome.columns()
    assert len(run.segments) == 9  # 3 methods x 3 segments
    assert read_segments(tmp_path / "segments.csv") == run.segments
    # every attempt of the script is in attempts.csv, read back equal to the rows in memory
    # (ff 3 x 1, sc 3 x 4, dongsi 190 + 2 + 2)
    back = read_attempts(tmp_path / "attempts.csv")
    assert len(back) == 3 + 12 + 194
    rows = lambda recs: sorted(tuple(r.to_row().items()) for r in recs)  # noqa: E731
    assert rows(back) == rows(run.attempts)


def test_successful_poses_are_written_in_tum(tmp_path):
    from types import SimpleNamespace

    from scipy.spatial.transform import Rotation

    from ffinit_core.eval.trajectories import write_attempt_poses
    from ffinit_core.io.trajectory import read_tum

    t = T0 + FRAME_NS * np.array([0, 2, 5, 7, 10], dtype=np.int64)
    R = Rotation.from_rotvec(np.outer(np.linspace(0, 0.4, 5), [0.2, 0.3, 0.9])).as_matrix()
    p = np.outer(np.linspace(0, 0.5, 5), [1.0, -0.5, 0.1])
    res = SimpleNamespace(
        window=SimpleNamespace(t_ns=t),
        refined=SimpleNamespace(R_G_Ii=R, p_G_Ii=p),
        truth=SimpleNamespace(R_G_Ii=R[::-1].copy(), p_G_Ii=-p),
    )
    est, gt = write_attempt_poses(res, tmp_path / "room1" / "ff", 3)
    assert est.name == "seg003_est.tum" and gt.name == "seg003_gt.tum"
    t_r, p_r, q_r = read_tum(est)
    assert np.array_equal(t_r, t)
    assert np.allclose(p_r, p, atol=1e-9)
    assert np.allclose(Rotation.from_quat(q_r).as_matrix(), R, atol=1e-8)
    t_g, p_g, _ = read_tum(gt)
    assert np.array_equal(t_g, t) and np.allclose(p_g, -p, atol=1e-9)
    # a failed attempt (no window) writes nothing
    assert write_attempt_poses(SimpleNamespace(window=None), tmp_path, 0) == []


def test_methods_together_give_the_rows_of_each_alone():
    from ffinit_core.eval.protocol import run_segment_methods

    src = ScriptedSource()
    seg = split_segments(src.frame_times("s"), 10.0, 0.5)[1]
    kw = dict(seq="s", window_s=0.5, t0_ns=T0, clock=frozen_clock)
    together = run_segment_methods({m: src.attempt_fn("s", m) for m in METHODS}, seg, **kw)
    for m in METHODS:
        alone = run_segment(src.attempt_fn("s", m), seg, method=m, **kw)
        assert [r.to_row() for r in alone] == [r.to_row() for r in together[m]]


def test_rows_read_back_equal_the_rows_in_memory(tmp_path):
    rec = record_from_result(
        _result("ff", T0 + NS, True),
        seq="s", method="ff", sweep="", segment=0, attempt=0,
        t_new_ns=T0 + NS, t0_ns=T0, window_ns=NS // 2, wall_ms=1.23456789,
    )  # fmt: skip
    rec.gravity_deg_linear = None
    rec2 = record_from_result(
        SimpleResult(errors={"scale_pct_refined": 1.0 / 3.0 + 1e-14}, timing={"x": 1.0000004}),
        seq="s", method="ff", sweep="", segment=0, attempt=1,
        t_new_ns=T0 + NS, t0_ns=T0, window_ns=NS // 2, wall_ms=1.23456789,
    )  # fmt: skip
    rec.attempts_in_segment = rec2.attempts_in_segment = 2
    log = AttemptLog(tmp_path / "attempts.csv")
    log.append([rec, rec2])
    back = read_attempts(tmp_path / "attempts.csv")
    assert back == [rec, rec2]
    assert rec2.scale_pct_refined == 0.3333333333 and rec2.time_ms == 1.235


class SimpleResult:
    def __init__(self, errors: dict, timing: dict):
        self.success, self.failure = True, None
        self.errors, self.timing_ms = errors, timing


def test_shared_prediction_computes_once_and_charges_each_attempt():
    from types import SimpleNamespace

    from ffinit_core.models.base import Prediction
    from ffinit_core.session import PredictionMemo, _charge_hit

    class Counting:
        name = "emulator:test"
        calls = 0

        def key(self) -> str:
            return "k"

        def predict(self, images, camera, t_ns):
            Counting.calls += 1
            return Prediction(np.ones((2, 3, 4, 3), np.float32), np.ones((2, 3, 4)), "m", {})

    cam = SimpleNamespace(width=4, height=3, K=np.eye(3))
    model = PredictionMemo(Counting())
    a = model.predict(None, cam, np.array([1, 2]))
    assert model.last[0] is False
    with pytest.raises(ValueError):
        a.points_C0[:] = 7.0  # a method cannot change what the next one sees (read-only)
    b = model.predict(None, cam, np.array([1, 2]))
    assert Counting.calls == 1 and model.last[0] is True
    assert float(b.points_C0.max()) == 1.0
    model.predict(None, cam, np.array([1, 3]))
    assert Counting.calls == 2
    res = SimpleNamespace(timing_ms={"prediction": 0.5, "total": 10.0})
    _charge_hit(res, (True, 200.0))
    assert res.timing_ms == {"prediction": 200.0, "total": 209.5}
    res = SimpleNamespace(timing_ms={"prediction": 150.0, "total": 160.0})
    _charge_hit(res, (False, 150.0))  # computed here: unchanged
    assert res.timing_ms == {"prediction": 150.0, "total": 160.0}


def test_two_sequences_give_a_success_rate_per_sequence(tmp_path):
    run = run_protocol(tmp_path, ["a", "b"], METHODS, ScriptedSource(), progress=False,
                       clock=frozen_clock)  # fmt: skip
    write_tables(tmp_path, run.segments, run.attempts, METHODS)
    text = (tmp_path / "summary.md").read_text()
    assert "| Ours (FF) | 6 | 100.0 |" in text  # 3 segments of each sequence
    assert "## Success rate per sequence (%)" in text
    assert "| Dong-Si | 66.7 | 66.7 |" in text
    assert [(s.seq, s.method) for s in run.segments][:4] == [
        ("a", "ff"), ("a", "ff"), ("a", "ff"), ("a", "sc")
    ]  # fmt: skip


# ----------------------------------------------------------------- tracking (issue 12)
TRACK_CALLS = {"n": 0}


class TrackedSource(ScriptedSource):
    """ScriptedSource whose successes are tracked with scripted outcomes per (method,
    segment): ff ok 0.02 m / track.ate 0.8 m / track.diverged; sc ok 0.1 m everywhere;
    dongsi (segment 0 never initializes) the tracker raises / ok 0.3 m."""

    SCRIPT = {
        ("ff", 0): (0.02, None), ("ff", 1): (0.8, "track.ate"), ("ff", 2): (0.05, "track.diverged"),
        ("sc", 0): (0.1, None), ("sc", 1): (0.1, None), ("sc", 2): (0.1, None),
        ("dongsi", 1): "raise", ("dongsi", 2): (0.3, None),
    }  # fmt: skip

    def track_fn(self, seq: str, method: str):
        from types import SimpleNamespace

        def track(result: InitResult, t_end_ns: int):
            TRACK_CALLS["n"] += 1
            seg = int((result.t_new_ns - T0) // (10 * NS))
            assert t_end_ns == T0 + min(10 * (seg + 1) * NS, 501 * FRAME_NS + 1) - 1
            script = self.SCRIPT[(method, seg)]
            if script == "raise":
                raise ValueError("scripted tracker crash")
            ate, reason = script
            failure = None if reason is None else Failure("track", reason, f"{reason} here")
            return SimpleNamespace(traj_ate_m=ate, traj_ate_deg=1.0, failure=failure)

        return track


def _run_tracked(out: Path, src, jobs: int = 1):
    run = run_protocol(out, ["s"], METHODS, src, segment_s=10.0, jobs=jobs, progress=False,
                       clock=frozen_clock, track=True, write_poses=False)  # fmt: skip
    write_tables(out, run.segments, run.attempts, METHODS)
    return run


def test_tracked_success_rate_by_hand(tmp_path):
    TRACK_CALLS["n"] = 0
    run = _run_tracked(tmp_path, TrackedSource())
    assert TRACK_CALLS["n"] == 8  # once per initialized segment: 3 + 3 + 2
    rows = {m: summarize_method(m, run.segments, run.attempts) for m in METHODS}
    assert rows["ff"].sr_pct == 100.0 and rows["ff"].sr_track_pct == pytest.approx(100 / 3)
    assert rows["sc"].sr_track_pct == 100.0
    assert rows["dongsi"].sr_pct == pytest.approx(200 / 3)
    assert rows["dongsi"].sr_track_pct == pytest.approx(100 / 3)  # the crash is no success
    # Traj. ATE: tracks that ran to the end (ok or over the bound), not the diverged one
    assert rows["ff"].traj_ate_m == pytest.approx(0.41)
    assert rows["dongsi"].traj_ate_m == pytest.approx(0.3)
    assert rows["ff"].tracks == {"ok": 1, "track.ate": 1, "track.diverged": 1}
    assert rows["dongsi"].tracks == {"ok": 1, "track.error": 1}
    segs = read_segments(tmp_path / "segments.csv")
    assert segs == run.segments
    assert [s.success_tracked for s in segs if s.method == "ff"] == [True, False, False]
    assert [s.success_tracked for s in segs if s.method == "dongsi"] == [False, False, True]
    err = [a for a in run.attempts if a.track == "track.error"]
    assert len(err) == 1 and "ValueError: scripted tracker crash" in err[0].track_message
    assert read_attempts(tmp_path / "attempts.csv") == run.attempts
    table = (tmp_path / "summary.md").read_text()
    assert (
        "| Ours (FF) | 3 | 100.0 | 33.3 |" in table and "| Ours (SC) | 3 | 100.0 | 100.0 |" in table
    )
    assert "## Tracking outcomes" in table
    import cv2

    paths = write_figures(tmp_path, run.segments, run.attempts, METHODS)
    assert paths[-1].name == "traj_ate.png"  # only a tracked run has it
    img = cv2.imread(str(paths[-1]))
    assert img is not None and float(img.std()) > 5.0


def test_tracked_run_resumes_without_retracking(tmp_path):
    ref = tmp_path / "ref"
    _run_tracked(ref, TrackedSource())
    out = tmp_path / "interrupted"
    CALLS["n"] = 0
    with pytest.raises(KeyboardInterrupt):
        _run_tracked(out, TrackedSource(interrupt_at=200))  # inside segment 1 (see above)
    CALLS["n"], TRACK_CALLS["n"] = 0, 0
    _run_tracked(out, TrackedSource())
    assert TRACK_CALLS["n"] == 8 - 2  # segment 0's two tracks were kept in attempts.csv
    for name in ("attempts.csv", "segments.csv", "summary.md"):
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name


def test_tracked_and_untracked_runs_do_not_mix(tmp_path):
    from ffinit_core.errors import ConfigError

    _run(tmp_path, ScriptedSource())
    with pytest.raises(ConfigError, match="other parameters"):
        _run_tracked(tmp_path, TrackedSource())


def test_attempts_written_before_the_tracking_columns_still_resume(tmp_path):
    from ffinit_core.eval.protocol import AttemptRecord

    run = _run(tmp_path, ScriptedSource())
    legacy = AttemptRecord.legacy_columns()
    with (tmp_path / "attempts.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    with (tmp_path / "attempts.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=legacy, extrasaction="ignore", lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    back = read_attempts(tmp_path / "attempts.csv")
    assert len(back) == len(run.attempts) and all(r.track == "" for r in back)
    assert [r.gravity_deg_linear for r in back] == [r.gravity_deg_linear for r in run.attempts]
