"""Every acceptance check of an attempt with its margin, the window's evidence, cancellation.

Truth: the option table (thresholds), the Failure a stage returns (a failed check's numbers),
the simulator's ground truth (the integrated rotation of a window), and what the stages
measured (their records, read by an observer).
"""

from __future__ import annotations

import numpy as np
import pytest

from app.result_json import result_to_json
from ffinit_core.init import checks
from ffinit_core.init.records import Failure
from ffinit_core.methods import METHODS
from ffinit_core.methods.base import CancelToken, Method
from ffinit_core.options import OPTIONS, InitConfig
from ffinit_core.pipeline import initialize
from ffinit_core.types import NS_PER_S


class Recorder:
    def __init__(self):
        self.records = {}

    def on_stage(self, stage, record):
        self.records.setdefault(stage, record)


@pytest.fixture(scope="module")
def seq(sim_seq):
    """2 s TUM-VI rig with IMU noise and biases (the realistic case)."""
    return sim_seq(duration_s=2.0)


@pytest.fixture(scope="module")
def clean(sim_seq):
    return sim_seq(duration_s=2.0, imu_noise=False, bias=False)


def _t(seq, s: float) -> int:
    return seq.t0_ns + int(s * NS_PER_S)


CFG = InitConfig.for_dataset("tumvi", model="perfect")


def test_every_accept_option_names_a_check_that_names_it():
    """The accept group of the option table and the check table describe the same checks:
    each accept option's doc starts with the reason it guards, whose check names it back."""
    for spec in OPTIONS.values():
        if spec.group != "accept":
            continue
        reason = spec.doc.split(":", 1)[0]
        assert reason in checks.CHECKS, (spec.name, reason)
        assert checks.CHECKS[reason].option == spec.name, reason
    for check in checks.CHECKS.values():
        assert check.option is None or check.option in OPTIONS, check.name
        assert check.category in ("obs", "lin", "nl", "cov")
    for method in METHODS.values():
        assert set(method.checks) <= set(checks.CHECKS), method.name


@pytest.mark.parametrize("method", ["ff", "sc", "dongsi", "lc", "dep_ab", "dep_const"])
def test_a_success_reports_every_check_with_its_measured_value(seq, method):
    rec = Recorder()
    res = initialize(seq, _t(seq, 1.2), CFG.replace(method=method), observers=(rec,))
    assert res.success, res.failure
    # Dong-Si runs without the mean-residual gate (OpenVINS has none): declared, skipped
    skipped = [c.name for c in res.checks if c.status == "skipped"]
    assert skipped == (["nl.residual"] if method == "dongsi" else [])
    evaluated = [c for c in res.checks if c.status != "skipped"]
    names = [c.name for c in evaluated]
    declared = checks.WINDOW_CHECKS + METHODS[method].checks
    # every declared check evaluated, in pipeline order (repeats: a second evaluation)
    assert list(dict.fromkeys(names)) == list(dict.fromkeys(n for n in declared if n in names))
    assert set(declared) <= set(names) | set(skipped)
    for c in evaluated:
        assert c.status == "pass", c
        spec = checks.CHECKS[c.name]
        if spec.direction == "":  # a check without numbers (a model's camera poses given)
            assert c.measured is None and c.threshold is None, c
            continue
        assert c.measured is not None and np.isfinite(c.measured), c
        assert spec.passes(c.measured, c.threshold)
        if c.name == "obs.window_outside":  # the window length less the 1 ms start tolerance
            assert c.threshold == pytest.approx(res.params["window"] - 1e-3, abs=1e-12)
        elif c.name == "lin.rank_deficient" and method in ("ff", "sc"):
            assert c.threshold == 7  # rank_rtol defines the rank; 7 unknowns
        elif c.name == "lin.rank_deficient":  # a baseline's rows or rank against its unknowns
            assert c.measured >= c.threshold > 6
        elif c.option is not None:  # the option that set it (a baseline may use its own)
            assert c.threshold == pytest.approx(float(res.params[c.option]), rel=1e-12)
    by = {c.name: c for c in res.checks}
    win = rec.records["window"]
    # margins from numbers the checks did not make: the stage records and the option table
    accept = CFG.accept
    assert by["obs.low_rotation"].margin == pytest.approx(
        win.rotation_deg - accept.min_rotation_deg, abs=1e-12
    )
    if method != "dongsi":  # Dong-Si: no mean-residual gate (skipped, above)
        assert by["nl.residual"].margin == pytest.approx(
            res.refined.mean_residual_px - accept.max_reproj_residual_px, abs=1e-12
        )
    assert by["obs.low_rotation"].measured == win.rotation_deg
    assert by["obs.too_few_frames"].measured == win.n_frames
    if method != "dongsi":
        assert by["nl.residual"].measured == res.refined.mean_residual_px
    eig = np.linalg.eigvalsh(res.covariance.matrix)
    assert by["cov.singular"].measured == pytest.approx(eig.min(), rel=1e-9)
    if method in ("ff", "sc"):
        assert by["obs.too_few_samples"].measured == len(rec.records["samples"])
        assert by["lin.ransac_inliers"].measured == rec.records["ransac"].inlier_ratio
        assert by["lin.residual"].measured == res.linear.mean_residual
    # the --json contract carries them
    out = result_to_json(res)
    assert [c["name"] for c in out["checks"]] == [c.name for c in res.checks]
    assert all(c["passed"] for c in out["checks"] if c["name"] not in skipped)


def _window_rotation(seq, t_new_ns: int) -> float:
    """The window's rotation as its record says when the gate lets it pass (defaults)."""
    rec = Recorder()
    initialize(seq, t_new_ns, CFG, observers=(rec,))
    return rec.records["window"].rotation_deg


def _measured(reason: str, rec: Recorder, res, seq) -> float | None:
    """What a failing check must have measured, from the stages' own records (the refused
    window's: the same window in an attempt that passes the gate; None: the stage fails
    before it reports anything the number could be read from)."""
    r = rec.records
    return {
        "obs.low_rotation": lambda: _window_rotation(seq, res.t_new_ns),
        # a confidence threshold above every cell of the map leaves no sample
        "obs.too_few_samples": lambda: 0.0 if np.all(r["prediction"].conf < 100.0) else None,
        "lin.rank_deficient": lambda: float(r["linear_system"].rank),
        "lin.ransac_inliers": lambda: None,  # RANSAC reports its result only when it passes
        "lin.residual": lambda: res.linear.mean_residual,
        "nl.residual": lambda: res.refined.mean_residual_px,
    }[reason]()


@pytest.mark.parametrize(
    "change,reason,threshold",
    [
        ({"min_rotation": 300.0}, "obs.low_rotation", 300.0),
        ({"conf_threshold": 100.0}, "obs.too_few_samples", OPTIONS["min_samples"].default),
        ({"keyframes": 2}, "lin.rank_deficient", 7),  # 7 unknowns (rank_rtol sets the rank)
        ({"ransac_threshold": 1e-9}, "lin.ransac_inliers", OPTIONS["ransac_min_inliers"].default),
        ({"max_linear_residual": 1e-12}, "lin.residual", 1e-12),
        ({"max_reproj_residual": 1e-3}, "nl.residual", 1e-3),
    ],
)
def test_a_failure_marks_its_check_and_the_rest_not_reached(seq, change, reason, threshold):
    rec = Recorder()
    res = initialize(seq, _t(seq, 1.2), CFG.replace(**change), observers=(rec,))
    f = res.failure
    assert f is not None and f.reason == reason
    failed = [c for c in res.checks if c.status == "fail"]
    assert len(failed) == 1 and failed[0] is res.failed_check()
    c = failed[0]
    assert c.name == f.reason and c.measured == f.measured and c.threshold == f.threshold
    # the threshold is the one set (or the table's), the margin measured - threshold of
    # numbers from outside the check: the stage records
    assert c.threshold == pytest.approx(threshold, rel=1e-12)
    measured = _measured(reason, rec, res, seq)
    if measured is not None:
        assert c.margin == pytest.approx(measured - threshold, rel=1e-9, abs=1e-12)
    else:
        assert c.margin < 0  # below its minimum (the check's direction is >=)
    assert not checks.CHECKS[c.name].passes(c.measured, c.threshold)
    k = res.checks.index(c)
    assert all(x.status == "pass" for x in res.checks[:k])
    after = res.checks[k + 1 :]
    declared = checks.WINDOW_CHECKS + METHODS["ff"].checks
    assert after and all(x.status == "not reached" for x in after)
    assert [x.name for x in after] == [
        n for n in declared if n not in {y.name for y in res.checks[: k + 1]}
    ]
    assert result_to_json(res)["checks"][k]["passed"] is False


def test_ransac_off_skips_its_check(seq):
    res = initialize(seq, _t(seq, 1.2), CFG.replace(ransac=False))
    assert res.success
    by = {c.name: c.status for c in res.checks}
    assert by["lin.ransac_inliers"] == "skipped" and by["nl.residual"] == "pass"


def test_a_method_returning_only_failures_gets_its_check_recorded(seq, monkeypatch):
    """A method written before the checks (``ctx.check(Failure)`` only) still reports its
    failing check, with the direction its numbers break, and its declared checks after it."""
    import ffinit_core.methods as registry

    def run(ctx):
        ctx.check(None)
        ctx.check(Failure("lin", "lin.made_up", "42 > 7", 42.0, 7.0))

    legacy = Method("legacy", "Legacy", run, False, False, checks=("lin.made_up", "nl.residual"))
    monkeypatch.setitem(registry.METHODS, "legacy", legacy)
    res = initialize(seq, _t(seq, 1.2), CFG.replace(method="legacy"))
    assert res.failure.reason == "lin.made_up"
    names = [(c.name, c.status) for c in res.checks]
    assert names[:4] == [(n, "pass") for n in checks.WINDOW_CHECKS]
    assert names[4:] == [("lin.made_up", "fail"), ("nl.residual", "not reached")]
    c = res.checks[4]
    assert c.direction == "<=" and c.margin == 35.0


def test_refused_window_keeps_its_evidence(seq, clean):
    """A window refused by the rotation gate still has its IMU signal and its truth."""
    res = initialize(seq, _t(seq, 1.2), CFG.replace(min_rotation=300.0))
    assert res.failure.reason == "obs.low_rotation" and res.window is None
    exc = res.excitation
    assert exc is not None and exc.rotation_deg[-1] == pytest.approx(res.failure.measured, 1e-12)
    assert len(exc.keyframe_t_ns) == CFG.window.keyframes and exc.t_new_ns == res.t_new_ns
    assert exc.gyro_norm.shape == exc.accel_norm.shape == (len(exc.t_ns) - 1,)
    assert res.truth is not None and res.truth.path_G.shape[1] == 3
    assert np.allclose(res.truth.path_G[0], 0.0)
    # the path ends at the newest keyframe's true position (relative to I0)
    assert np.allclose(res.truth.path_G[-1], res.truth.p_G_Ii[-1], atol=1e-9)


@pytest.mark.parametrize("which", ["clean", "seq"])
def test_accumulated_rotation_is_the_true_rotation_within_imu_noise(seq, clean, which):
    """rotation_deg (the gate's number) against ∫|ω_true| dt from the ground-truth
    orientations: the IMU's discretization (clean), plus bias and white noise (seq)."""
    s = clean if which == "clean" else seq
    res = initialize(s, _t(s, 1.5), CFG)
    exc = res.excitation
    t = np.linspace(exc.t_ns[0], exc.t_ns[-1], 2001).round().astype(np.int64)
    R = s.gt.rotation(t)
    true_deg = np.degrees(np.sum((R[:-1].inv() * R[1:]).magnitude()))
    T = (exc.t_ns[-1] - exc.t_ns[0]) / NS_PER_S
    b_g = np.linalg.norm(s.gt.biases(int(exc.t_ns[0]))[0]) if which == "seq" else 0.0
    noise = s.calib.imu_noise.gyro_noise * np.sqrt(T) if which == "seq" else 0.0
    bound = np.degrees(b_g * T + 3 * noise) + 0.005 * true_deg
    assert abs(exc.rotation_deg[-1] - true_deg) <= bound, (exc.rotation_deg[-1], true_deg, bound)
    assert true_deg > 5.0  # a real rotation, not two zeros


class StopAfter(CancelToken):
    """A token that turns itself on after ``n`` checkpoints inside ``stage``."""

    def __init__(self, stage: str, n: int):
        super().__init__()
        self.target, self.left = stage, n

    @property
    def cancelled(self) -> bool:
        if self.stage == self.target:
            self.left -= 1
        return self.left < 0


@pytest.mark.parametrize("stage,trace", [("ransac", "ransac"), ("refine", "refine")])
def test_cancellation_inside_the_loops(seq, stage, trace):
    cfg = CFG.replace(ransac_threshold=1e-9, ransac_iterations=2000) if stage == "ransac" else CFG
    token = StopAfter(stage, 3)
    res = initialize(seq, _t(seq, 1.2), cfg, cancel=token)
    f = res.failure
    assert f.category == "cancelled" and f"during {stage}" in f.message
    # stopped inside the loop: some of its steps ran, fewer than without the token
    full = initialize(seq, _t(seq, 1.2), cfg)
    assert 0 < len(res.traces[trace]) < len(full.traces[trace])
    assert res.failed_check() is None
    assert [c.status for c in res.checks if c.status != "pass"][:1] == ["not reached"]


def test_a_token_set_before_the_attempt_stops_it_at_once(seq):
    token = CancelToken()
    token.cancel()
    res = initialize(seq, _t(seq, 1.2), CFG, cancel=token)
    assert res.failure.category == "cancelled" and res.failure.reason == "cancelled"
    assert all(c.status == "not reached" for c in res.checks)
