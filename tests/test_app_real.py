"""The app on the real pipeline: rendered sequences, the emulated model, and real EuRoC data."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SHARED_DATA

from app.overview import counts, outcome_of, run_overview
from app.recording import column, new_stream, read_rrd_bytes
from app.rerun_sink import RerunSink
from app.worker import run_request
from ffinit_core.camera import model_grid_for
from ffinit_core.init.window import attempt_times
from ffinit_core.io.catalog import load_sequence
from ffinit_core.session import InitializerSession

STATIC_EUROC = SHARED_DATA / "euroc_v101_static"


def _record(sequence, window_index: int, params: dict):
    rec = new_stream()
    mem = rec.memory_recording()
    sink = RerunSink(rec, sequence=sequence, grid=model_grid_for(sequence))
    session = InitializerSession(sequence, base=params)
    out = run_request(session, window_index, {}, sink=sink)
    rec.flush()
    return out, read_rrd_bytes(mem.drain_as_bytes())


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """The angle between two vectors of any length (well conditioned at small angles)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b)), a @ b)))


def test_real_attempt_logs_every_entity(sim_seq):
    seq = sim_seq(duration_s=2.0)
    out, ent = _record(seq, 10, {"model": "perfect", "grid_n": 3, "keyframes": 5})
    res = out.result
    assert res.success, res.failure
    samples, ransac = out.records["samples"], out.records["ransac"]
    ids = column(ent["world/points/sampled"], "Points3D:class_ids")[0]
    assert len(ids) == len(samples) == ids.count(0) + ids.count(1)
    assert ids.count(0) == int(np.sum(ransac.inlier_mask))
    assert len(column(ent["world/scale_grid"], "LineStrips3D:labels")[0]) == 9
    for i in range(5):
        assert f"world/keyframes/estimate/kf{i}" in ent and f"world/keyframes/truth/kf{i}" in ent
        assert f"world/keyframes/estimate/kf{i}/image" in ent
    assert "world/keyframes/estimate/kf5" not in ent
    arrows = {
        k: np.array(column(ent[f"world/gravity/{k}"], "Arrows3D:vectors")[0][0])
        for k in ("linear", "refined", "truth")
    }
    # the angle between the drawn refined and true arrows is the metric's gravity error
    # (atan2 of |a x b| and a.b: the arrows are float32, ~1e-7 off unit length, which
    # arccos(a.b) turns into 0.002 deg at a 0.14 deg angle; atan2 ignores the length)
    angle = _angle_deg(arrows["refined"], arrows["truth"])
    assert np.isclose(angle, res.errors["gravity_deg_refined"], atol=1e-3)
    angle_lin = _angle_deg(arrows["linear"], arrows["truth"])
    assert np.isclose(angle_lin, res.errors["gravity_deg_linear"], atol=1e-3)
    # truth keyframe 0 sits at the I0 camera: origin offset by p_I_C only
    t_est = column(ent["world/keyframes/estimate/kf0"], "Transform3D:translation")[0][0]
    t_true = column(ent["world/keyframes/truth/kf0"], "Transform3D:translation")[0][0]
    assert np.allclose(t_est, t_true, atol=1e-6)


@pytest.mark.shared_data
def test_static_real_window_logs_obs_category_and_reason():
    """The real EuRoC V1_01 clip: the drone stands still, the rotation gate must refuse."""
    seq = load_sequence(STATIC_EUROC)
    out, ent = _record(seq, 5, {"model": "perfect"})
    f = out.result.failure
    assert f.category == "obs" and f.reason == "obs.low_rotation"
    text = column(ent["diagnostics/failure"], "TextLog:text")[0][0]
    assert "[obs] obs.low_rotation" in text
    from app.evidence import fmt

    assert f"measured {fmt(f.measured)}, threshold {fmt(f.threshold)}" in text
    assert f.measured < f.threshold == 5.0  # EuRoC gate 5°


def test_overview_counts_agree_with_windows_one_by_one(sim_seq):
    seq = sim_seq(rig="euroc", duration_s=1.0, seed=2)
    params = {"model": "perfect"}
    entries = run_overview(InitializerSession(seq, base=params), {})
    ends = attempt_times(seq.frames.t_ns, 0.5)
    assert [e.t_new_ns for e in entries] == [int(t) for t in ends]  # one outcome per window
    single = InitializerSession(seq, base=params)  # fresh models: nothing shared
    outcomes = [outcome_of(run_request(single, i, {}).result) for i in range(len(ends))]
    c = counts(entries)
    assert c == {k: outcomes.count(k) for k in c}
    assert [e.outcome for e in entries] == outcomes


def test_memoized_prediction_gives_the_same_attempt_as_a_fresh_model(sim_seq):
    """Re-running a window with other parameters reuses the prediction: same answer."""
    seq = sim_seq(duration_s=2.0)
    params = {"model": "vggt", "seed": 3}
    warm = InitializerSession(seq, base=params)
    run_request(warm, 12, {"K": 100})
    again = run_request(warm, 12, {"K": 60}).result
    model = warm.model(warm.config())
    assert model.hits == 1
    fresh = run_request(InitializerSession(seq, base=params), 12, {"K": 60}).result
    assert again.success == fresh.success and again.failure == fresh.failure
    for key, value in fresh.errors.items():
        assert again.errors[key] == value, key


def _why_recording(sequence, t_new_ns: int, **explain_kw):
    """A "why?" recorded by the panel's WhyRecorder (one attempt of the ``why`` timeline per
    substituted attempt) into a memory recording: (explanation, entities)."""
    from app.explain_view import WhyRecorder
    from ffinit_core.explain import explain_attempt

    rec = new_stream()
    mem = rec.memory_recording()
    sink = RerunSink(rec, sequence=sequence, grid=model_grid_for(sequence))
    observers_for = WhyRecorder(sink, 0, t_new_ns, {"window_index": 10})

    session = InitializerSession(sequence, base={"model": "vggt", "keyframes": 5})
    e = explain_attempt(session, t_new_ns, observers_for=observers_for, **explain_kw)
    observers_for.close()
    rec.flush()
    return e, read_rrd_bytes(mem.drain_as_bytes())


def test_parallel_why_records_the_serial_entities(sim_seq):
    """The panel's "why?" with the Rerun sink, its substituted attempts run in 2 worker
    processes: the sink receives their stages afterwards and records the same attempts as
    the serial path: the same titles, the same drawn gravity arrows (whose angle to the true
    one is each attempt's gravity error) and the same keyframe images."""
    from ffinit_core.session_pool import SessionPool, SessionSpec

    seq = sim_seq(duration_s=2.0)
    t = int(attempt_times(seq.frames.t_ns, 0.5)[10])
    e1, serial = _why_recording(seq, t, jobs=1)
    spec = SessionSpec.of(InitializerSession(seq))
    with SessionPool(spec, 2) as pool:
        e2, parallel = _why_recording(seq, t, pool=pool)
    assert e1.verdict == e2.verdict and len(e1.trials) == len(e2.trials) >= 4
    assert set(parallel) == set(serial)
    for path, comp in [("world/gravity/refined", "Arrows3D:vectors"),
                       ("world/gravity/truth", "Arrows3D:vectors"),
                       ("world/keyframes/estimate/kf2/image", "EncodedImage:blob")]:  # fmt: skip
        a, b = column(serial[path], comp), column(parallel[path], comp)
        # the substituted attempts (an image is sent again only when its pixels change)
        assert len(a) >= (1 if "image" in path else 2) and a == b, path
    titles = [x for x in serial if x.startswith("diagnostics")]
    for path in titles:
        assert column(serial[path], "TextDocument:text") == column(
            parallel[path], "TextDocument:text"
        )
