"""Tracks computed once and shared: the continuous tracker's window tracks among the methods
of one window (AttemptContext.frame_tracks), the VIO's KLT among trackers starting at the
same frame (track.vio.FrameFeatures). The truth is the computation without sharing: a fresh
session per method, a fresh SensorData per tracker, which must give the same numbers bit for
bit; the sharing itself is checked by object identity, and the evaluation's charge (each
method's runtime as if it ran alone) by the recorded tracker time.
"""

from __future__ import annotations

import numpy as np
import pytest

from ffinit_core.session import open_session
from ffinit_core.track import start
from ffinit_core.track.inputs import sensor_data
from ffinit_core.track.vio import FEATURE_RUNS, run_vio
from ffinit_core.types import NS_PER_S

TRACKER_METHODS = ("dep_const", "dep_ab", "dongsi")


class Seen:
    """An observer keeping the frame tracks an attempt used."""

    def __init__(self):
        self.tracks = []

    def on_stage(self, stage, record):
        if stage == "frame_tracks":
            self.tracks.append(record)


def _numbers(result):
    """What an attempt decided and estimated (timing left out)."""
    out = {"success": result.success, "reason": getattr(result.failure, "reason", None),
           "errors": dict(result.errors)}  # fmt: skip
    ref = result.refined
    if ref is not None:
        for name in ("scales", "R_G_Ii", "p_G_Ii", "v_G_Ii", "b_g", "b_a", "g_I0"):
            out[name] = np.asarray(getattr(ref, name)).tolist()
    return out


@pytest.fixture(scope="module")
def seq_dir(sim_dir):
    return str(sim_dir(duration_s=3.0))


def test_methods_of_one_window_share_its_tracks_and_get_what_they_would_alone(seq_dir):
    shared = open_session(seq_dir, charge_memo_hits=True)
    t_new = int(shared.attempt_times()[len(shared.attempt_times()) // 2])
    seen = {m: Seen() for m in TRACKER_METHODS}
    together = {m: shared.attempt(t_new, method=m, observers=[seen[m]]) for m in TRACKER_METHODS}
    first = seen[TRACKER_METHODS[0]].tracks[0]
    for m in TRACKER_METHODS:
        assert len(seen[m].tracks) == 1 and seen[m].tracks[0] is first  # computed once
        alone = open_session(seq_dir).attempt(t_new, method=m)  # nothing to share with
        assert _numbers(together[m]) == _numbers(alone), m
    assert not first.pixels.flags.writeable  # no method can change what the others see
    # the charge: a method that reused the tracks reports the time they took to compute
    window = together[TRACKER_METHODS[0]].window
    ((_, ms),) = window.shared_tracks.values()
    for m in TRACKER_METHODS[1:]:
        assert together[m].timing_ms["sampling"] >= ms
        assert together[m].timing_ms["total"] >= ms


def test_without_the_charge_a_reused_window_is_tracked_once_and_not_charged(seq_dir, monkeypatch):
    """The app (charge_memo_hits off): re-running a window with another method does not track
    it again and is charged nothing for it (counted calls, not timed)."""
    from ffinit_core.methods.base import AttemptContext

    calls, charged = [], []
    track, shared = AttemptContext._track_window, AttemptContext._shared_frame_tracks

    def counted(self):
        calls.append(1)
        return track(self)

    def recorded(self, key):
        out = shared(self, key)
        charged.append(self.charged_ms)
        return out

    monkeypatch.setattr(AttemptContext, "_track_window", counted)
    monkeypatch.setattr(AttemptContext, "_shared_frame_tracks", recorded)
    session = open_session(seq_dir)
    t_new = int(session.attempt_times()[3])
    for method in ("dep_const", "dep_ab"):
        session.attempt(t_new, method=method)
    assert len(calls) == 1 and charged == [0.0, 0.0]


@pytest.fixture(scope="module")
def clean(sim_seq):
    return sim_seq(duration_s=3.0, imu_noise=False, bias=False)


def _start(seq, t_s: float, scale: float = 1.0):
    t = int(seq.frames.t_ns[0]) + int(t_s * NS_PER_S)
    sigmas = np.r_[np.full(3, 0.01), np.full(3, 0.01), np.full(3, 0.02), np.full(3, 5e-4),
                   np.full(3, 0.09)]  # fmt: skip
    s = start.start_from_truth(seq, t, np.diag(sigmas**2))
    return s if scale == 1.0 else start.scaled(s, scale)


def _track_numbers(res):
    return [np.asarray(a).tolist() for a in (res.p_G_I, res.q_G_I, res.v_G_I, res.b_g,
                                               res.num_tracks, res.num_obs)]  # fmt: skip


def test_trackers_from_one_frame_share_the_klt_and_track_as_they_would_alone(clean):
    """Two different starts at the same frame (the true one and a 20 % scale error), then a
    third at another frame: each equals its own run on fresh sensor data."""
    t_end = int(clean.frames.t_ns[-1])
    data = sensor_data(clean)
    starts = [_start(clean, 1.0), _start(clean, 1.0, 1.2), _start(clean, 1.5)]
    shared = [run_vio(data, s, t_end) for s in starts]
    assert len(data.feature_runs) == 2  # one per start frame
    for s, res in zip(starts, shared, strict=True):
        alone = run_vio(sensor_data(clean), s, t_end)
        assert _track_numbers(res) == _track_numbers(alone)
        assert res.failure is None
    assert _track_numbers(shared[0]) != _track_numbers(shared[1])  # the smoother's own
    np.testing.assert_array_equal(shared[0].num_tracks, shared[1].num_tracks)  # same KLT


def test_feature_runs_are_bounded_and_other_images_never_share(clean):
    t_end = int(clean.frames.t_ns[-1])
    data = sensor_data(clean)
    for t_s in (1.0, 1.2, 1.4, 1.6):
        run_vio(data, _start(clean, t_s), t_end)
    assert len(data.feature_runs) == FEATURE_RUNS  # a long session does not grow
    blank = type(data)(**{**data.__dict__, "images": lambda idx: [
        np.zeros_like(im) for im in data.images(idx)]})  # fmt: skip
    res = run_vio(blank, _start(clean, 1.6), t_end)  # same frame as a kept run
    assert res.num_tracks.max() == 0  # its own (blank) images, not the kept run's tracks
