"""The debugger's track toggle (issue 12, part 4): the VIO from an attempt in the status, the
scene, the Rerun recording and the sequence overview.

Truths: a closed-form 4-DoF transform (the drawn truth sits on the estimate by the inverse of
the Traj. ATE's alignment); the noise-free 4 s render with the perfect model, where the
tracked path must meet the issue's 2 cm (as tests/test_track_vio.py); and an ATE bound far
below what any tracker reaches (0.01 mm), which must turn an initialized window into the
overview's ``track`` outcome.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import viser
from scipy.spatial.transform import Rotation

from app.overview import OverviewJob
from app.panel_html import track_html
from app.recording import RecordingBook, new_stream, read_rrd_bytes
from app.rerun_sink import RerunSink
from app.scene import track_paths
from app.viser_panel import VizPanel
from app.worker import run_request
from ffinit_core.session import open_session
from ffinit_core.types import NS_PER_S

PERFECT = {"model": "perfect", "method": "ff", "track_window": 3.0}


def test_track_paths_put_the_truth_on_the_estimate_by_the_inverse_alignment():
    """p_true = R_z(35°) (p_est + d_i) + t: the drawn truth is p_est + d_i, so the gap drawn at
    row i is exactly |d_i| whatever the yaw and offset."""
    rng = np.random.default_rng(4)
    p_est = rng.normal(size=(20, 3))
    d = rng.normal(scale=0.05, size=(20, 3))
    R = Rotation.from_euler("z", 35, degrees=True).as_matrix()
    t = np.array([1.0, -2.0, 0.5])
    track = SimpleNamespace(p_est=p_est, p_true=(p_est + d) @ R.T + t, R_align=R, t_align=t)
    est, truth = track_paths(track)
    assert np.allclose(est, p_est)
    assert np.allclose(np.linalg.norm(truth - est, axis=1), np.linalg.norm(d, axis=1), atol=1e-12)


@pytest.fixture(scope="module")
def session(sim_dir):
    return open_session(str(sim_dir(duration_s=4.0, imu_noise=False, bias=False)))


def window_at(session, t_s: float) -> int:
    """The window index whose newest frame is nearest t_s after the sequence's start."""
    ends = np.asarray(session.attempt_times(0.5))
    t = int(session.sequence.frames.t_ns[0]) + int(t_s * NS_PER_S)
    return int(np.argmin(np.abs(ends - t)))


def test_run_request_tracks_and_logs_the_paths_and_the_error(session):
    book = RecordingBook()
    rec = new_stream(book.recording_id)
    mem = rec.memory_recording()
    sink = RerunSink(rec, sequence=session.sequence, book=book)
    k = window_at(session, 1.0)
    out = run_request(session, k, PERFECT, sink=sink, track=True)
    assert out.result.success and out.track_error is None
    tr = out.track
    assert tr.failure is None and tr.traj_ate_m < 0.02  # noise-free: the 2 cm
    span_s = (tr.t_ns[-1] - tr.t_ns[0]) / NS_PER_S
    assert span_s > 2.5  # 3 s from the window's start, cut to the 4 s render's end
    # the status says it, in the tracked colour
    assert 'data-track="tracked"' in track_html(out) and "Traj. ATE" in track_html(out)
    # the drawn gap is the ATE's per-row error (the Traj. ATE is their RMS)
    est, truth = track_paths(tr)
    gap = np.linalg.norm(truth - est, axis=1)
    ok = np.isfinite(tr.error_m)
    assert np.allclose(gap[ok], tr.error_m[ok], atol=1e-9)
    assert np.sqrt(np.mean(tr.error_m[ok] ** 2)) == pytest.approx(tr.traj_ate_m, rel=1e-6)
    rec.flush()
    logged = read_rrd_bytes(mem.drain_as_bytes())
    assert {"world/track/estimate", "world/track/truth", "diagnostics/track/error_m"} <= set(logged)
    assert "diagnostics/track/outcome" in logged
    # without the toggle nothing is tracked
    plain = run_request(session, k, PERFECT)
    assert plain.track is None and plain.track_error is None


def test_overview_with_tracking_counts_only_tracked_successes(session):
    """An ATE bound of 0.01 mm: the window initializes but cannot track within it, so the
    overview's entry is ``track`` / ``track.ate``, not a success; without tracking the same
    window is a success."""
    strict = {**PERFECT, "track_ate_bound": 1e-5}
    job = OverviewJob(session, strict, track=True)
    plain = OverviewJob(session, strict)
    k = window_at(session, 1.0)
    # step straight to window k (the overview runs in order; earlier windows are not the test)
    job.ends = job.ends[k : k + 1]
    plain.ends = plain.ends[k : k + 1]
    assert job.step() is False and plain.step() is False
    assert plain.entries[0].outcome == "success"
    assert (job.entries[0].outcome, job.entries[0].reason) == ("track", "track.ate")


def test_panel_track_toggle_draws_the_tracked_path(session):
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    start = {k: v for k, v in PERFECT.items() if k != "track_window"}
    panel = VizPanel(
        server, session, start=start, window_index=window_at(session, 1.0), overview=False,
        auto_run=False, track=True,
    )  # fmt: skip
    try:
        panel.request_run()
        assert panel.wait_idle(300)
        assert 'data-track="tracked"' in panel.h_status.content
        assert {"/attempt/track/estimate", "/attempt/track/truth"} <= set(panel._nodes)
        panel.h_track.value = False  # toggled off: the next attempt has no track
        panel.request_run()
        assert panel.wait_idle(300)
        assert "ffinit-track" not in panel.h_status.content
        assert not any(n.startswith("/attempt/track/") for n in panel._nodes)
    finally:
        panel.close()
        server.stop()
