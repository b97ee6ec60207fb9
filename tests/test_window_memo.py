"""The window stage shared and lazy: a compare runs it once (the session's window memo),
keyframe images are decoded only when something reads them, and every method's result is
the one it gives alone (the truth: attempts without the memo)."""

from __future__ import annotations

import numpy as np
import pytest

from ffinit_core.init.checks import WINDOW_CHECKS
from ffinit_core.options import InitConfig
from ffinit_core.pipeline import WindowMemo, initialize
from ffinit_core.session import InitializerSession
from ffinit_core.types import NS_PER_S


@pytest.fixture(scope="module")
def room1():
    from ffinit_core.session import load_sequence

    return load_sequence("room1")


def _summary(res) -> tuple:
    out = [res.success, None if res.failure is None else res.failure.reason]
    for est in (res.linear, res.refined):
        out.append(None if est is None else np.asarray(est.g_I0).tolist())
    # every check with its margin, the window's (memoized) ones included
    out.append(tuple((c.name, c.status, c.measured, c.threshold) for c in res.checks))
    return tuple(out)


def test_compare_shares_one_window_stage_and_changes_no_result(room1):
    session = InitializerSession(room1, base={"model": "perfect"})
    t = int(session.attempt_times()[200])
    methods = ("ff", "sc", "dongsi")
    shared = session.compare(t, methods=methods)
    assert session._windows.hits == len(methods) - 1
    for m, res in shared.items():  # every attempt shows the window's gates it passed
        window = [(c.name, c.status) for c in res.checks[:4]]
        assert window == [(name, "pass") for name in WINDOW_CHECKS], m
    # the same window and preintegration objects for all methods (one window stage) ...
    windows = {id(r.window) for m, r in shared.items() if m != "dongsi"}  # dongsi: own poses
    assert len(windows) == 1
    # ... and results equal to attempts without any memo
    for m in methods:
        cfg = session.config({"method": m})
        alone = initialize(room1, t, cfg, model=session.model(cfg))
        assert _summary(shared[m]) == _summary(alone), m


def test_a_refused_window_gives_every_method_its_evidence_and_checks(room1):
    """With the memo, the second method's attempt at a window the rotation gate refuses
    still carries the IMU signal, the truth and the window checks (those of an attempt
    without the memo; the gate's measured value is the signal's integrated rotation)."""
    session = InitializerSession(room1, base={"model": "perfect", "min_rotation_deg": 360.0})
    t = int(session.attempt_times()[200])
    shared = session.compare(t, methods=("ff", "sc"))
    assert session._windows.hits == 1
    for m, res in shared.items():
        alone = initialize(room1, t, session.config({"method": m}))
        assert res.failure.reason == alone.failure.reason == "obs.low_rotation", m
        assert _summary(res) == _summary(alone), m
        assert res.window is None and res.truth is not None and alone.truth is not None
        assert res.excitation.rotation_deg[-1] == pytest.approx(res.failure.measured, rel=1e-9)
        assert np.array_equal(res.excitation.t_ns, alone.excitation.t_ns)
        # the window's gates as evaluated, with their measured values: 3 pass, rotation fails
        window = [(c.name, c.status) for c in res.checks[:4]]
        assert window == list(zip(WINDOW_CHECKS, ("pass", "pass", "pass", "fail"), strict=True))
        assert all(c.measured is not None for c in res.checks[:4])
        assert res.checks[3].threshold == 360.0


def test_the_memo_keys_on_the_options_the_window_stage_reads(room1):
    cfg = InitConfig.for_dataset(room1.dataset)
    t = room1.t0_ns + int(12.5 * NS_PER_S)
    base = WindowMemo.key(t, cfg)
    assert WindowMemo.key(t, cfg.replace(method="sc")) == base
    assert WindowMemo.key(t, cfg.replace(K=5)) == base  # sampling is not the window stage
    for change in ({"keyframes": 6}, {"window_s": 1.0}, {"bias": "truth"},
                   {"min_rotation_deg": 1.0}, {"max_imu_gap_s": 0.5}):  # fmt: skip
        assert WindowMemo.key(t, cfg.replace(**change)) != base, change
    assert WindowMemo.key(t + 1, cfg) != base


class _Windows:
    def __init__(self):
        self.window = None

    def on_stage(self, stage, record):
        if stage == "window":
            self.window = record


def test_keyframe_images_are_decoded_only_when_something_reads_them(room1):
    session = InitializerSession(room1, base={"model": "perfect"})
    t = int(session.attempt_times()[120])
    ff = session.config({"method": "ff"})
    first = session.attempt(t, ff)  # the model reads the images: decoded
    assert first.window.images is not None and first.window.images.shape[0] == 5
    # the prediction held by the memo: an FF attempt decodes no image, same result
    seen = _Windows()
    again = initialize(room1, t, ff, model=session.model(ff), observers=(seen,))
    assert seen.window.images is None and seen.window.load is not None
    assert _summary(again) == _summary(first)
    # Dong-Si tracks the raw frames itself: the keyframe images are never decoded
    seen = _Windows()
    ds = initialize(room1, t, session.config({"method": "dongsi"}), observers=(seen,))
    assert seen.window.images is None, ds.failure
    # and a reader gets them on demand: the same pixels the attempt's model saw
    assert np.array_equal(seen.window.keyframe_images(), first.window.images)


def test_a_substituted_sequence_runs_its_own_window_stage(room1):
    """explain's noise-free IMU (session.attempt(sequence=...)) must not be served the
    session's memoized window of the noisy IMU: the result is the variant's own (an attempt
    on it without any memo), and differs from the original's."""
    from ffinit_core.explain import noise_free_sequence

    clean = noise_free_sequence(room1)
    if isinstance(clean, str):
        pytest.skip(clean)
    session = InitializerSession(room1, base={"model": "perfect"})
    t = int(session.attempt_times()[200])
    cfg = session.config({"method": "ff"})
    noisy = session.attempt(t, cfg)
    hits = session._windows.hits
    variant = session.attempt(t, cfg, sequence=clean)
    assert session._windows.hits == hits
    alone = initialize(clean, t, cfg, model=session.model(cfg))
    assert _summary(variant) == _summary(alone)
    assert _summary(variant) != _summary(noisy)
