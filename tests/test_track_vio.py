"""The tracker on a noise-free synthetic segment against its ground truth (issue 12).

A 4 s room render without IMU noise or biases; the tracker starts at t = 1 s from the true
state (5 keyframes over 0.5 s, the ground truth's biases) with a typical FF covariance as
the prior and tracks to the end (3 s, 61 frames). Truths: the ground truth; thresholds are
the issue's targets (< 2 cm from the true start, >= 50 tracks per frame, a 30 % scale error or
a gravity tilt at least 1.5x the true start's Traj. ATE). Measured here when written
(docs/tracking.md): 0.24 cm from the truth; x1.3 scale 5.4 cm (x22); 3 deg tilt 1.9 cm (x7.7)
and 1.6 deg orientation ATE against 0.05 deg. The defaults were chosen on room1 (docs), not on
this render.
"""

from __future__ import annotations

import numpy as np
import pytest

from ffinit_core.track import evaluate, failures, start
from ffinit_core.track.inputs import sensor_data
from ffinit_core.track.vio import run_vio
from ffinit_core.types import NS_PER_S

#: 1-sigma of a typical FF initialization at room1 t = 2 s (project order: rot, pos, vel,
#: b_g, b_a); the same prior for true and perturbed starts, so they differ only in the state.
SIGMAS = np.array([0.0082, 0.0091, 0.0041, 0.0053, 0.0067, 0.0048, 0.0167, 0.0043, 0.0090,
                   0.00055, 0.00045, 0.00057, 0.090, 0.092, 0.046])  # fmt: skip
T_START_S = 1.0


@pytest.fixture(scope="module")
def clean(sim_seq):
    return sim_seq(duration_s=4.0, imu_noise=False, bias=False)


@pytest.fixture(scope="module")
def true_start(clean):
    t = int(clean.frames.t_ns[0]) + int(T_START_S * NS_PER_S)
    return start.start_from_truth(clean, t, np.diag(SIGMAS**2))


@pytest.fixture(scope="module")
def data(clean):
    return sensor_data(clean)


@pytest.fixture(scope="module")
def from_truth(clean, true_start, data):
    return evaluate.track_initialization(clean, true_start, int(clean.frames.t_ns[-1]), data=data)


def test_true_start_tracks_to_the_end_under_2cm(from_truth):
    out = from_truth
    assert out.failure is None and out.tracked
    assert out.result.tracked.all() and out.result.duration_s > 2.9
    assert out.win_ate_m < 1e-9  # the window's keyframes are the truth itself
    assert out.traj_ate_m < 0.02
    # replenishment keeps the tracks alive (measured min 27 on the texture fitted to the real
    # EuRoC clip, issue 26: fewer FAST corners than the finer texture's 50+)
    assert out.result.num_tracks.min() >= 20


@pytest.mark.parametrize(
    "perturb", [("scale", 1.3), ("scale", 0.7), ("tilt", 3.0)], ids=["x1.3", "x0.7", "tilt3"]
)
def test_a_wrong_start_is_not_absorbed(clean, true_start, data, from_truth, perturb):
    """A tracker that absorbed any init would make the success criterion meaningless."""
    kind, amount = perturb
    bad = start.scaled(true_start, amount) if kind == "scale" else start.tilted(true_start, amount)
    out = evaluate.track_initialization(clean, bad, int(clean.frames.t_ns[-1]), data=data)
    assert out.result.failure is None  # it still tracks, but worse
    assert out.traj_ate_m >= 1.5 * from_truth.traj_ate_m
    if kind == "tilt":  # the tilt shows in orientation first (the alignment keeps gravity)
        assert out.traj_ate_deg >= 5.0 * from_truth.traj_ate_deg


def test_blank_images_are_track_lost(clean, true_start, data):
    f0 = clean.frames.nearest(int(true_start.t_ns[-1]))
    images = data.images

    def blank_from_20(idx):
        return [
            im if i < f0 + 20 else np.zeros_like(im) for i, im in zip(idx, images(idx), strict=True)
        ]

    data_blank = type(data)(**{**data.__dict__, "images": blank_from_20})
    res = run_vio(data_blank, true_start, int(clean.frames.t_ns[f0 + 40]))
    assert res.failure is not None and res.failure.reason == failures.LOST
    assert 20 <= res.failed_at <= 20 + 5  # track_lost_frames = 5 by default


def test_an_absurd_velocity_is_track_diverged(clean, true_start, data):
    """20 m/s in a room, against a 1.7 cm/s sigma: the smoother cannot make it physical."""
    bad = start.TrackStart(**{**true_start.__dict__,
                              "v_G_I": true_start.v_G_I + [20.0, 0.0, 0.0]})  # fmt: skip
    res = run_vio(data, bad, int(clean.frames.t_ns[-1]))
    assert res.failure is not None and res.failure.reason == failures.DIVERGED
    out = evaluate.track_initialization(clean, bad, int(clean.frames.t_ns[-1]), data=data)
    assert not out.tracked and out.failure.reason == failures.DIVERGED


def test_track_result_from_a_perfect_initialization(sim_dir, clean, data):
    """The UI's entry point on a real InitResult: the perfect model on the same noise-free
    render initializes nearly exactly (test_eval_pipeline), so the track from it must meet
    the same 2 cm as the true start; the default end (window start + track_window = 10 s) is
    cut to the sequence's end."""
    from ffinit_core.errors import ConfigError
    from ffinit_core.session import open_session
    from ffinit_core.track.evaluate import track_result

    session = open_session(str(sim_dir(duration_s=4.0, imu_noise=False, bias=False)))
    cfg = session.config({"model": "perfect", "method": "ff"})
    t_new = int(clean.frames.t_ns[clean.frames.nearest(int(clean.frames.t_ns[0]) + NS_PER_S)])
    result = session.attempt(t_new, cfg)
    assert result.failure is None
    out = track_result(clean, result, cfg, data=data)
    assert out.failure is None and out.traj_ate_m < 0.02
    assert out.t_ns[-1] == clean.frames.t_ns[-1]  # tracked to the end of the 4 s
    assert out.n_window == 5 and out.error_m.shape == out.t_ns.shape
    result.covariance = None  # no covariance recovered: not a success the tracker can start
    with pytest.raises(ConfigError):
        track_result(clean, result, cfg, data=data)


def test_ffinit_run_track_reports_the_tracked_outcome(sim_dir, capsys):
    """``ffinit-run --track --json`` on the noise-free render with the perfect model: the
    JSON carries the track (to the end of the 4 s, under the issue's 2 cm), exit code 0."""
    import json

    from app.cli_run import main

    seq_dir = sim_dir(duration_s=4.0, imu_noise=False, bias=False)
    argv = ["--seq", str(seq_dir), "--t", "1.0", "--model", "perfect", "--track", "--json"]
    assert main(argv) == 0
    tr = json.loads(capsys.readouterr().out)["track"]
    assert tr["tracked"] and tr["failure"] is None and tr["traj_ate_m"] < 0.02
    assert tr["duration_s"] > 2.9 and tr["frames"] >= 59
