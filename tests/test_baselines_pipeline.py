"""The baselines through the pipeline on a rendered sequence (3 s, TUM-VI rig, the perfect
model): every method fills the result contract (linear and refined solutions scored against
the simulator's truth, singular values, the contract's timing keys), reports its own stages
in STAGES order, and a window it cannot use ends in a categorized failure."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from app.result_json import TIMING_KEYS
from ffinit_core.init.records import STAGES
from ffinit_core.models.base import Prediction
from ffinit_core.options import InitConfig
from ffinit_core.pipeline import initialize

BASELINES = ("dongsi", "lc", "dep_ab", "dep_const")
OWN_STAGES = {
    "dongsi": {"frame_tracks", "pose_selection"},
    "lc": {"prediction", "aligned_trajectory", "frame_tracks"},
    "dep_ab": {
        "prediction",
        "frame_tracks",
        "depth_priors",
        "depth_affine",
        "depth_affine_refined",
    },  # fmt: skip
    "dep_const": {"prediction", "frame_tracks", "depth_priors", "depth_affine_refined"},
}


class Recorder:
    def __init__(self) -> None:
        self.stages: list[str] = []
        self.records: dict[str, Any] = {}

    def on_stage(self, stage: str, record: Any) -> None:
        self.stages.append(stage)
        self.records[stage] = record


@pytest.fixture(scope="module")
def seq(sim_seq):
    return sim_seq()  # the shared 3 s TUM-VI room


@pytest.fixture(scope="module")
def results(seq):
    out = {}
    cfg = InitConfig.for_dataset("tumvi", model="perfect")
    for m in BASELINES:
        rec = Recorder()
        res = initialize(seq, seq.t0_ns + int(2.5e9), cfg.replace(method=m), observers=[rec])
        out[m] = (res, rec)
    return out


@pytest.mark.parametrize("method", BASELINES)
def test_each_baseline_fills_the_result_contract(results, method):
    res, rec = results[method]
    assert res.success, res.failure
    e = res.errors
    # the perfect model, a noisy IMU with real-sized biases, 0.5 s (measured: linear
    # 0.3-1.8 deg, refined 0.1-0.5 deg)
    assert e["gravity_deg_linear"] < 3.0 and e["gravity_deg_refined"] < 1.0
    assert e["velocity_mps_refined"] < 0.1
    metric = method in ("dongsi", "lc")  # metric VI-BA: no scale estimate to score
    assert (e["scale_pct_refined"] is None) == metric
    if not metric:
        assert e["scale_pct_refined"] < 5.0
    if method in ("lc", "dep_ab"):
        assert e["scale_pct_linear"] is not None
    assert len(res.linear_info["singular_values"]) > 0
    assert set(res.timing_ms) <= set(TIMING_KEYS)
    assert res.covariance is not None and res.covariance.matrix.shape == (15, 15)
    # stages: each once, in contract order, the method's own among them
    assert len(set(rec.stages)) == len(rec.stages)
    order = [STAGES.index(s) for s in rec.stages]
    assert order == sorted(order) and rec.stages[-1] == "result"
    assert OWN_STAGES[method] <= set(rec.stages)


def test_dongsi_keyframes_are_its_selected_poses(results):
    res, rec = results["dongsi"]
    sel = rec.records["pose_selection"]
    assert np.array_equal(res.window.t_ns, sel.t_ns) and sel.min_meas == 2
    assert res.window.t_ns[-1] == res.t_new_ns and len(sel.t_ns) >= 6
    assert res.refined.R_G_Ii.shape[0] == len(sel.t_ns) == res.truth.R_G_Ii.shape[0]


def test_dongsi_runs_without_the_mean_residual_gate_and_with_openvins_iteration_cap(seq):
    """OpenVINS's MLE has no mean-residual gate: with a threshold no VI-BA can meet (1e-6 px)
    Dong-Si still initializes and records nl.residual as skipped; the option
    dongsi_residual_gate brings the gate back. Its iteration cap is dongsi_max_iterations
    (OpenVINS init_dyn_mle_max_iter, 50), not lm_max_iterations: capped at 1 the VI-BA
    does not converge and says so with that limit."""
    cfg = InitConfig.for_dataset("tumvi", model="perfect").replace(
        method="dongsi", max_reproj_residual=1e-6
    )
    assert cfg.baselines.dongsi_max_iterations == 50 and not cfg.baselines.dongsi_residual_gate
    t = seq.t0_ns + int(2.5e9)
    off = initialize(seq, t, cfg)
    assert off.success, off.failure
    assert {c.name: c.status for c in off.checks}["nl.residual"] == "skipped"
    assert off.refined.iterations < 50
    on = initialize(seq, t, cfg.replace(dongsi_residual_gate=True))
    assert not on.success and on.failure.reason == "nl.residual"
    capped = initialize(seq, t, cfg.replace(dongsi_max_iterations=1, lm_max_iterations=100))
    assert capped.failure.reason == "nl.not_converged" and "limit 1)" in capped.failure.message


def test_depth_records_describe_the_affine(results):
    res, rec = results["dep_ab"]
    pri = rec.records["depth_priors"]
    assert len(pri) > 20 and np.all(pri.depth > 0)
    # perfect depth: metric = true_scale * predicted, no shift. The closed form's a and b
    # trade off over the room's narrow depth range (measured, issue 14's world: a 4 % and
    # 20 % off, b -0.06 and 0.15 m; issue 26's fitted texture: a 7.6 % off, b 0.04 m); the
    # VI-BA with the depth factors separates them (measured: a within 2 %, b <= 0.022 m in
    # all five keyframes; with the fitted texture's tracks a within 3.5 %, b <= 0.060 m;
    # Dep.(Const.)'s a within 1.3 %)
    scale = rec.records["prediction"].meta["true_scale"]
    assert rec.records["depth_affine"].stage == "linear" and res.errors["scale_pct_linear"] < 15
    aff = rec.records["depth_affine_refined"]
    assert aff.stage == "refined" and aff.frame.tolist() == [0, 1, 2, 3, 4]
    assert np.all(np.abs(aff.a / scale - 1) < 0.05) and np.all(np.abs(aff.b) < 0.08)
    const = results["dep_const"][1].records["depth_affine_refined"]
    assert np.all(np.abs(const.a / scale - 1) < 0.02) and np.all(const.b == 0)
    traj = results["lc"][1].records["aligned_trajectory"]
    assert traj.R_G_Ci.shape[0] == 5 and np.linalg.norm(traj.b_g) < 0.2


class NoPoses:
    """A point-map model without a camera head (wraps the perfect emulator)."""

    name = "no-poses"

    def __init__(self, seq):
        from ffinit_core.models.emulator import Emulator

        self.inner = Emulator(seq, "perfect")

    def key(self) -> str:
        return self.name

    def predict(self, images, camera, t_ns) -> Prediction:
        p = self.inner.predict(images, camera, t_ns)
        meta = {k: v for k, v in p.meta.items() if k not in ("R_C0_Ci", "p_C0_Ci")}
        return Prediction(p.points_C0, p.conf, self.name, meta)


@pytest.mark.parametrize("method", ("lc", "dep_ab", "dep_const"))
def test_a_model_without_camera_poses_is_a_categorized_failure(seq, method):
    cfg = InitConfig.for_dataset("tumvi", method=method)
    res = initialize(seq, seq.t0_ns + int(2.5e9), cfg, model=NoPoses(seq))
    assert not res.success and res.failure.reason == "obs.no_camera_poses"


@pytest.mark.parametrize("method", BASELINES)
def test_too_few_features_is_a_categorized_failure(seq, method):
    cfg = InitConfig.for_dataset("tumvi", method=method, model="perfect", baseline_min_features=500)
    if method == "dongsi":  # its first gate is the window's feature count (OpenVINS's 0.75 x 50)
        cfg = cfg.replace(dongsi_min_db_ratio=0.0)
    res = initialize(seq, seq.t0_ns + int(2.5e9), cfg)
    f = res.failure
    assert f is not None and f.reason == "obs.too_few_tracks" and f.category == "obs"
    assert f.measured < f.threshold == 500
