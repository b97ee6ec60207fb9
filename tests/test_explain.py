"""Counterfactual explanations (ffinit_core.explain) on windows whose cause is known by
construction: every case is a small noise-free simulated sequence with one ingredient
spoiled on purpose (a gyro bias, a model's pose error, too little rotation, gross outliers),
so the right answers are known; each test lists the verdicts it accepts (one, but for the
bias case: see there), and the errors are checked against the simulator's truth.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest

from ffinit_core import imu as imu_mod
from ffinit_core.explain import Outcome, Trial, TruePosesModel, decide, explain_attempt
from ffinit_core.explain.verdict import TIE_DEG
from ffinit_core.models.base import Prediction
from ffinit_core.models.emulator import Emulator
from ffinit_core.models.factory import make_model
from ffinit_core.models.profiles import resolve_profile
from ffinit_core.session import InitializerSession
from ffinit_core.types import ImuData

#: A gyro bias far above real sensors' (BIAS_GYRO_RANGE tops at 0.08 rad/s per axis).
LARGE_GYRO_BIAS = np.array([0.25, -0.2, 0.3])


@pytest.fixture(scope="module")
def clean_seq(sim_seq):
    """3 s handheld room, IMU without noise and without biases: every error is injected."""
    return sim_seq(scene="room", duration_s=3.0, imu_noise=False, bias=False, seed=2)


class Factory:
    """make_model for the session: named emulator profiles with overrides, else the default
    factory; ``wrap`` applies to every model (a property of the data, not of one model). A
    module-level class, so it pickles: the explanation's worker processes build the same."""

    def __init__(self, overrides_by_name: dict, wrap=None):
        self.overrides_by_name, self.wrap = overrides_by_name, wrap

    def __call__(self, name, sequence, seed, cache_dir):
        if name in self.overrides_by_name:
            base, over = self.overrides_by_name[name]
            model = Emulator(sequence, resolve_profile(base, over), seed=seed)
        else:
            model = make_model(name, sequence, seed, cache_dir)
        return self.wrap(model) if self.wrap is not None else model


def _middle(session: InitializerSession) -> int:
    times = session.attempt_times()
    return int(times[len(times) * 2 // 3])


def bias_case(clean_seq) -> tuple[InitializerSession, int]:
    """A large constant gyro bias added to the IMU and recorded in the truth."""
    imu = clean_seq.imu
    gt = clean_seq.gt
    seq = dataclasses.replace(
        clean_seq,
        imu=ImuData(imu.t_ns, imu.gyro + LARGE_GYRO_BIAS, imu.accel),
        gt=dataclasses.replace(gt, b_g=gt.b_g + LARGE_GYRO_BIAS, _cache={}),
    )
    session = InitializerSession(seq, base={"model": "perfect"})
    return session, _middle(session)


def test_injected_gyro_bias_is_explained_by_the_biases(clean_seq):
    """A large constant gyro bias added to the IMU and recorded in the truth: linearized at
    zero, the linear rows disagree and RANSAC keeps under 1 % of them (lin.ransac_inliers).
    Two answers are right: the true biases (the cause) and RANSAC off (what a user can do:
    with every row kept the attempt succeeds too). Both succeed within 0.2 deg; the verdict
    names the one with the smaller gravity error, or RANSAC when the two are within
    verdict.TIE_DEG (the tie rule itself: test_a_tie_within_the_tolerance_goes_to_the_option)."""
    e = explain_attempt(*bias_case(clean_seq))
    assert not e.original.success, e.table()
    assert e.explained_by in {("biases",), ("ransac",)}, e.table()
    assert e.cause == e.explained_by[0], e.table()
    for name in ("biases", "ransac"):
        trial = e.trial(name)
        assert trial.outcome.success, e.table()
        assert trial.outcome.gravity_deg < 0.2
    # the IMU is no longer the spec's: regenerating it is refused, with the reason
    why = {n["name"]: n["why"] for n in e.not_possible}
    assert "noise" in why and "spec" in why["noise"]


def _success(names: tuple[str, ...], cause: str, gravity: float | None) -> Trial:
    errors = {} if gravity is None else {"gravity_deg_refined": gravity}
    return Trial(names, "+".join(names), cause, Outcome(True, errors=errors))


def test_a_tie_within_the_tolerance_goes_to_the_option():
    """The failure-branch rule of verdict.decide on hand-made trials: the smallest gravity
    error wins unless another success is within TIE_DEG of it, then what a user can act on
    (RANSAC, samples, the window) beats an ideal (the biases, the model); a pair only when
    no single succeeds; without truth the tier alone decides."""
    base = Outcome(False, "lin", "lin.ransac_inliers")
    biases = _success(("biases",), "biases", 0.100)
    near = _success(("ransac",), "ransac", 0.100 + 0.5 * TIE_DEG)
    far = _success(("ransac",), "ransac", 0.100 + 2.0 * TIE_DEG)
    pair = _success(("samples", "ransac"), "samples+ransac", 0.0)
    assert decide(base, [biases, near])[1] == ("ransac",)
    assert decide(base, [near, biases])[1] == ("ransac",)  # order of the trials aside
    assert decide(base, [biases, far])[1] == ("biases",)
    assert decide(base, [far, biases, pair])[1] == ("biases",)
    assert decide(base, [pair])[1] == ("samples", "ransac")
    blind = [_success(("model",), "model", None), _success(("window",), "motion", None)]
    assert decide(base, blind)[1] == ("window",)
    cause, names, text = decide(base, [biases, far])
    assert cause == "biases" and "(also: ransac)" in text


def pose_case(clean_seq) -> tuple[InitializerSession, int]:
    """The perfect emulator with a 2 deg per-frame pose error."""
    make = Factory({"pose2": ("perfect", {"pose_rot_deg": 2.0})})
    session = InitializerSession(clean_seq, base={"model": "pose2"}, make_model=make)
    return session, _middle(session)


def test_pose_error_of_the_model_is_explained_by_the_model(clean_seq):
    """The perfect emulator with a 2 deg per-frame pose error: only the model is wrong."""
    e = explain_attempt(*pose_case(clean_seq))
    assert not e.original.success, e.table()
    assert e.cause == "model", e.table()
    assert e.trial("model").outcome.gravity_deg < 0.2


def rotation_case(clean_seq) -> tuple[InitializerSession, int]:
    """The window whose rotation grows most when it is twice as long, the rotation threshold
    just above its own rotation (so the gate refuses it by construction)."""
    session = InitializerSession(clean_seq, base={"model": "perfect"})
    t_all = session.attempt_times(1.0)
    rot = lambda t, L: imu_mod.rotation_angle_deg(clean_seq.imu, int(t - L * 1e9), int(t))  # noqa: E731
    r05 = np.array([rot(t, 0.5) for t in t_all])
    r10 = np.array([rot(t, 1.0) for t in t_all])
    k = int(np.argmax(r10 - r05))
    assert r10[k] > r05[k] + 2.0  # the sequence has a window that rotates more when longer
    threshold = float(r05[k] + 1.0)
    session.base["min_rotation"] = threshold
    return session, int(t_all[k])


def test_too_little_rotation_is_explained_by_the_motion(clean_seq):
    """The window with the least rotation of the sequence, the rotation threshold just above
    it (so the gate refuses it by construction) and below the rotation of a window twice as
    long: everything else ideal, the longer window succeeds."""
    e = explain_attempt(*rotation_case(clean_seq))
    assert e.original.reason == "obs.low_rotation", e.table()
    assert e.cause == "motion", e.table()
    assert e.explained_by == ("window",)
    assert e.trial("window").outcome.success


class Outliers:
    """Gross outliers in every point map: 30 % of the valid cells of frames 1..N-1 moved to
    2-4 x their distance from C0 (off their rays for every frame but C0)."""

    def __init__(self, inner, fraction: float = 0.3):
        self.inner, self.fraction = inner, fraction
        self.name = f"{inner.name}+outliers"

    def key(self) -> str:
        return self.inner.key() + ":outliers"

    def predict(self, images, camera, t_ns) -> Prediction:
        pred = self.inner.predict(images, camera, t_ns)
        pts = np.array(pred.points_C0)
        rng = np.random.default_rng(int(t_ns[-1]) % 2**32)
        valid = np.asarray(pred.conf) > 0
        valid[0] = False
        hit = valid & (rng.random(valid.shape) < self.fraction)
        pts[hit] *= rng.uniform(2.0, 4.0, (int(hit.sum()), 1)).astype(np.float32)
        return Prediction(pts, np.array(pred.conf), self.name, dict(pred.meta))


def outlier_case(clean_seq) -> tuple[InitializerSession, int]:
    """30 % gross outliers in every model's maps, RANSAC off, 2 samples per hypothesis."""
    make = Factory({}, wrap=Outliers)
    base = {"model": "perfect", "ransac": False, "ransac_samples": 2}
    session = InitializerSession(clean_seq, base=base, make_model=make)
    return session, _middle(session)


def test_gross_outliers_without_ransac_are_explained_by_ransac(clean_seq):
    """30 % gross outliers in every model's maps (the perfect one too) and RANSAC off. Its
    hypotheses take 2 samples per frame (8 in all: 0.7^8 = 6 % of them are clean, so 200
    iterations find one); with the default 10 per frame (40: 0.7^40 ~ 1e-6) RANSAC itself
    could not cope, and the verdict would rightly be unexplained."""
    e = explain_attempt(*outlier_case(clean_seq))
    assert not e.original.success, e.table()
    assert e.cause == "ransac", e.table()
    assert e.explained_by == ("ransac",)
    assert e.trial("ransac").outcome.success


class OnTruth:
    """make_model building the emulator on the full sequence (it needs the truth) for a
    session that sees none."""

    def __init__(self, full):
        self.full = full

    def __call__(self, name, sequence, seed, cache_dir):
        return make_model(name, self.full, seed)


def no_truth_case(clean_seq) -> tuple[InitializerSession, int]:
    """No ground truth and no spec (a recording), an emulated VGGT."""
    bare = dataclasses.replace(clean_seq, gt=None, spec=None, synthetic=False)
    session = InitializerSession(bare, base={"model": "vggt"}, make_model=OnTruth(clean_seq))
    return session, _middle(session)


def test_without_truth_lists_what_was_not_possible_and_runs_the_rest(clean_seq):
    """No ground truth and no spec (a recording): model, biases and noise cannot be
    substituted, the option substitutions still run, and no error is invented."""
    e = explain_attempt(*no_truth_case(clean_seq))
    why = {n["name"]: n["why"] for n in e.not_possible}
    assert set(why) == {"model", "biases", "noise"}
    assert "ground truth" in why["model"] and "ground truth" in why["biases"]
    assert "spec" in why["noise"]
    assert {t.names[0] for t in e.trials} >= {"samples", "ransac", "window", "keyframes"}
    assert all(t.outcome.gravity_deg is None for t in e.trials)
    assert e.original.gravity_deg is None
    assert "not possible" in e.table()


def test_true_poses_model_rebuilds_the_perfect_map(clean_seq):
    """The perfect emulator with a 2 deg pose error, its depths kept and its poses replaced by
    the true ones, is the perfect map (both in metres: x its true scale)."""
    from ffinit_core.camera import model_grid_for
    from ffinit_core.init.window import select_window
    from ffinit_core.options import InitConfig

    grid = model_grid_for(clean_seq)
    win = select_window(clean_seq, int(clean_seq.frames.t_ns[40]), InitConfig())
    posed = Emulator(clean_seq, resolve_profile("perfect", {"pose_rot_deg": 2.0}))
    fixed = TruePosesModel(posed, clean_seq).predict(win.images, grid, win.t_ns)
    perfect = Emulator(clean_seq, "perfect").predict(win.images, grid, win.t_ns)
    bad = posed.predict(win.images, grid, win.t_ns)
    both = (np.asarray(fixed.conf) > 0) & (np.asarray(perfect.conf) > 0)
    assert both[1:].mean() > 0.5
    a = np.asarray(fixed.points_C0, float)[both] * fixed.meta["true_scale"]
    b = np.asarray(perfect.points_C0, float)[both] * perfect.meta["true_scale"]
    c = np.asarray(bad.points_C0, float)[both] * bad.meta["true_scale"]
    assert np.max(np.linalg.norm(a - b, axis=1)) < 1e-3  # metres; float32 maps
    assert np.median(np.linalg.norm(c - b, axis=1)) > 1e-2  # the pose error was real


def test_noise_free_imu_is_the_motion_plus_the_true_biases(sim_seq):
    """The noise substitution's IMU of a noisy, biased simulated sequence, minus its true
    biases (the simulator's truth, at the IMU times), is the IMU the simulator writes for the
    same motion with neither noise nor biases, to the written precision."""
    from ffinit_core.explain import noise_free_sequence

    noisy = sim_seq()  # noise, biases and bias walk (the fixtures other tests render too)
    ideal = sim_seq(imu_noise=False, bias=False)
    got = noise_free_sequence(noisy)
    assert not isinstance(got, str), got
    b_g, b_a = noisy.gt.biases(got.imu.t_ns)
    assert np.array_equal(got.imu.t_ns, ideal.imu.t_ns)
    assert np.allclose(got.imu.gyro - b_g, ideal.imu.gyro, atol=1e-5)
    assert np.allclose(got.imu.accel - b_a, ideal.imu.accel, atol=1e-4)
    assert np.abs(noisy.imu.gyro - b_g - ideal.imu.gyro).max() > 1e-3  # the noise was real
    assert noise_free_sequence(noisy) is got  # kept: the spline fit is not repeated
    assert "no noise" in noise_free_sequence(ideal)


def test_replayed_predictions_are_reused_and_missing_ones_listed(clean_seq, tmp_path):
    """A prediction cache holding only the original window's prediction (a real model run
    elsewhere, replayed): the substitutions that keep its keyframes reuse it, those that need
    other keyframes are listed as not possible, the perfect model is computed (and stored)."""
    from ffinit_core.models.cache import CachedModel

    session = InitializerSession(clean_seq, base={"model": "vggt"}, cache_dir=tmp_path)
    t = _middle(session)
    cfg = session.config()
    filler = CachedModel(Emulator(clean_seq, "vggt"), tmp_path, "vggt")
    direct = InitializerSession(clean_seq, base={"model": "vggt"})
    win = direct.attempt(t).window
    from ffinit_core.camera import model_grid_for

    filler.predict(win.images, model_grid_for(clean_seq), win.t_ns)
    stored = lambda: sum(1 for p in tmp_path.rglob("*") if p.is_file())  # noqa: E731
    before = stored()
    e = explain_attempt(session, t, cfg)
    assert e.original.reason != "error.DataError", e.table()
    why = {n["name"]: n["why"] for n in e.not_possible}
    assert "prediction cache" in why["window"] and "prediction cache" in why["keyframes"]
    assert e.trial("biases") is not None and e.trial("model") is not None
    assert e.trial("model").outcome.reason != "error.DataError"
    assert stored() > before  # the perfect model's prediction was stored beside it


def _without_times(d):
    """An explanation's dict without its wall-clock times (they differ run to run)."""
    if isinstance(d, dict):
        return {k: _without_times(v) for k, v in d.items() if k != "time_ms"}
    if isinstance(d, list):
        return [_without_times(v) for v in d]
    return d


@pytest.mark.parametrize(
    "case, cause",
    [(bias_case, ("biases", "ransac")), (pose_case, ("model",)), (rotation_case, ("motion",)),
     (outlier_case, ("ransac",)), (no_truth_case, None)],
    ids=["biases", "model", "motion", "ransac", "no-truth"],
)  # fmt: skip
def test_parallel_explanation_is_the_serial_one(clean_seq, case, cause):
    """The substitutions run in 2 worker processes (each its own session, built from the
    pickled sequence and factory) give the serial explanation: the same verdict, trials,
    outcomes, errors, checks and not-possible list, in the same order (times aside); the
    verdict is one of those known by construction."""
    from ffinit_core.session_pool import SessionPool, SessionSpec

    session, t = case(clean_seq)
    serial = explain_attempt(session, t, jobs=1)
    spec = SessionSpec.of(session)
    assert not isinstance(spec, str), spec
    with SessionPool(spec, 2) as pool:
        parallel = explain_attempt(session, t, pool=pool)
        assert pool.tasks_run >= 4  # the original and its chain, the model, window, keyframes
        assert pool.restarts == 0
    if cause is not None:
        assert serial.cause in cause, serial.table()
    assert _without_times(parallel.to_dict()) == _without_times(serial.to_dict())


class ExitOnPerfect(Factory):
    """Factory whose perfect model kills the process building it (``os._exit``): in the
    parallel path, the worker that runs the model substitution."""

    def __call__(self, name, sequence, seed, cache_dir):
        if name.removeprefix("emulator:") == "perfect":
            os._exit(9)
        return super().__call__(name, sequence, seed, cache_dir)


def test_a_substitution_that_kills_its_worker_is_that_trials_error(clean_seq):
    """The pose-error case with a model substitution that kills its worker: that trial (and
    every pair with it) is an error, the pool restarts the worker, the other substitutions
    give what they give in the serial explanation of the same case, and the next
    explanation on the same pool runs."""
    from ffinit_core.session_pool import SessionPool, SessionSpec

    overrides = {"pose2": ("perfect", {"pose_rot_deg": 2.0})}
    reference = explain_attempt(*pose_case(clean_seq), jobs=1)
    session = InitializerSession(clean_seq, base={"model": "pose2"},
                                 make_model=ExitOnPerfect(overrides))  # fmt: skip
    t = _middle(session)
    with SessionPool(SessionSpec.of(session), 2) as pool:
        e = explain_attempt(session, t, pool=pool)
        died = [x for x in e.trials if x.outcome.reason == "error.WorkerDied"]
        assert e.trial("model") in died and all("model" in x.names for x in died)
        assert "exit code 9" in e.trial("model").outcome.message
        assert pool.restarts == len(died)
        assert e.cause != "model"
        for x in reference.trials:
            if x.names != ("model",):
                got = e.trial(*x.names)
                assert _without_times(dataclasses.asdict(got)) == _without_times(
                    dataclasses.asdict(x)
                )
        again = explain_attempt(session, t, pool=pool)
        assert pool.restarts == 2 * len(died)
        assert _without_times(again.to_dict()) == _without_times(e.to_dict())


class StageLog:
    """observers_for keeping (label, stage, record) of every attempt it is asked for."""

    def __init__(self):
        self.seen: list[tuple[str, str, object]] = []

    def __call__(self, label: str):
        seen = self.seen

        class One:
            def on_stage(self, stage, record):
                seen.append((label, stage, record))

        return (One(),)


def test_parallel_stages_reach_the_observers_as_in_serial(clean_seq):
    """With observers (the app's Rerun sink), the stages recorded in the workers are replayed
    to the caller's observers: the same attempts in the same order, each with the same
    stages, the same keyframe images and the same errors as the serial explanation's."""
    from ffinit_core.session_pool import SessionPool, SessionSpec

    session, t = bias_case(clean_seq)
    serial, parallel = StageLog(), StageLog()
    explain_attempt(session, t, jobs=1, observers_for=serial)
    with SessionPool(SessionSpec.of(session), 2) as pool:
        explain_attempt(session, t, pool=pool, observers_for=parallel)
    assert [s[:2] for s in parallel.seen] == [s[:2] for s in serial.seen]
    labels = [s[0] for s in serial.seen if s[1] == "result"]
    assert labels[0] == "original" and "the true biases" in labels
    for (_, stage, a), (_, _, b) in zip(serial.seen, parallel.seen, strict=True):
        if stage == "window":
            assert np.array_equal(a.keyframe_images(), b.keyframe_images())
        elif stage == "result":
            assert a.errors == b.errors and a.failure == b.failure
