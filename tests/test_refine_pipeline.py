"""The refinements end to end on the shipped room1 sample, through the pipeline and emulator.

The sample's own IMU biases are TUM-VI's residual ones (~1e-4 rad/s: the linear stage's
zero-bias linearization is then nearly exact). To make the refinement estimate biases, as a
raw sensor needs, the fixture regenerates the sample's IMU (the same noise samples, the
images shared) with EuRoC V1_01's raw-sensor biases (|b_g| 0.080 rad/s) and gives its ground
truth those biases; truth comes from the simulator (ground truth and the emulator's scale).
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

import numpy as np
import pytest

from ffinit_core.camera import model_grid_for
from ffinit_core.features.klt import track_klt
from ffinit_core.init.covariance import newest_covariance
from ffinit_core.init.records import CovarianceResult, RefinedSolution
from ffinit_core.init.refine_ff import refine_ff
from ffinit_core.init.refine_sc import refine_sc
from ffinit_core.init.regions import compute_regions
from ffinit_core.io.catalog import load_sequence
from ffinit_core.options import InitConfig
from ffinit_core.sim.generate import spec_imu


class Recorder:
    def __init__(self) -> None:
        self.records: dict[str, Any] = {}

    def on_stage(self, stage: str, record: Any) -> None:
        self.records[stage] = record


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    c = a @ b / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


V1_01_BIASES = {"imu.gyro_bias": [-0.00224703, 0.0215352, 0.0770299],
                 "imu.accel_bias": [-0.0180115, 0.0659796, 0.0309774]}  # fmt: skip


@pytest.fixture(scope="module")
def room1():
    seq = copy.copy(load_sequence("room1"))
    spec = {**copy.deepcopy(seq.spec), "world": V1_01_BIASES}
    sim = spec_imu(spec, seq.root.parent)
    assert np.array_equal(sim.imu.t_ns, seq.imu.t_ns)
    seq.imu = sim.imu
    seq.gt = dataclasses.replace(seq.gt, b_g=sim.b_g, b_a=sim.b_a)
    return seq, model_grid_for(seq)


def attempt(seq, t_s: float, config: InitConfig):
    """Pipeline run with a recorder: (result, refinement inputs) or None before linear."""
    from ffinit_core.pipeline import initialize

    rec = Recorder()
    result = initialize(seq, seq.t0_ns + int(t_s * 1e9), config, observers=[rec])
    r = rec.records
    if result.linear is None or "ransac" not in r or result.truth is None:
        return None
    return result, {
        "window": r["window"],
        "preint": r["preintegration"],
        "prediction": r["prediction"],
        "inliers": r["samples"].subset(r["ransac"].inlier_mask),
        "linear": result.linear,
    }


def test_perfect_model_all_three_methods_improve_on_the_linear_gravity(room1):
    seq, camera = room1
    cfg = InitConfig.for_dataset(seq.dataset, model="perfect")
    g = {m: [] for m in ("linear", "ff", "sc", "dongsi")}
    scale_ff = []
    for t_s in (12.5, 15.0, 20.0, 25.0, 30.0):
        out = attempt(seq, t_s, cfg)
        assert out is not None
        result, cap = out
        truth, lin = result.truth, cap["linear"]
        win, pre, inl = cap["window"], cap["preint"], cap["inliers"]
        regions = compute_regions(inl.points_C0, cfg.refine.grid_n)
        ff = refine_ff(win, pre, inl, lin, regions, cfg, seq.calib, camera)
        assert isinstance(ff, RefinedSolution) and ff.converged
        assert isinstance(newest_covariance(ff, cfg), CovarianceResult)
        tracks = track_klt(win.images, cfg.klt)
        sc = refine_sc(
            win, pre, inl, lin, regions, tracks, cap["prediction"], cfg, seq.calib, camera
        )
        from ffinit_core.pipeline import initialize

        # Dong-Si runs its own tracker and pose times: the registered method on the window
        ds_result = initialize(seq, seq.t0_ns + int(t_s * 1e9), cfg.replace(method="dongsi"))
        assert ds_result.failure is None, ds_result.failure
        ds = ds_result.refined
        g["linear"].append(angle_deg(lin.g_I0, truth.g_I0))
        for name, sol in (("ff", ff), ("sc", sc)):
            assert isinstance(sol, RefinedSolution), (name, sol)
            g[name].append(angle_deg(sol.g_I0, truth.g_I0))
        assert isinstance(ds, RefinedSolution)
        g["dongsi"].append(ds_result.errors["gravity_deg_refined"])  # at its own first pose
        scale_ff.append(abs(ff.scale / truth.scale - 1))
    med = {k: float(np.median(v)) for k, v in g.items()}
    # measured with V1_01's biases (|b_g| 0.080 rad/s): linear 2.49°, FF 0.41°, SC 1.23°,
    # Dong-Si 0.43° (issue 14's 0.022 rad/s draw: 1.73°, 0.12°, 0.26°, 0.20°); FF scale
    # 0.1-0.9 %
    assert all(f < lin for f, lin in zip(g["ff"], g["linear"], strict=True))
    assert med["ff"] < 0.5 and med["sc"] < 1.5 and med["dongsi"] < 0.6
    assert med["ff"] < 0.2 * med["linear"]
    assert np.median(scale_ff) < 0.01


def test_vggt_profile_refinement_improves_gravity_over_linear_on_20_windows(room1):
    seq, camera = room1
    cfg = InitConfig.for_dataset(seq.dataset, model="vggt")
    g_lin, g_ff = [], []
    for t_s in np.arange(2.0, 29.6, 1.25):
        out = attempt(seq, float(t_s), cfg)
        if out is None:
            continue  # refused before the refinement (e.g. obs.low_rotation)
        result, cap = out
        regions = compute_regions(cap["inliers"].points_C0, cfg.refine.grid_n)
        ff = refine_ff(
            cap["window"], cap["preint"], cap["inliers"], cap["linear"], regions, cfg,
            seq.calib, camera,
        )  # fmt: skip
        assert isinstance(ff, RefinedSolution)
        g_lin.append(angle_deg(cap["linear"].g_I0, result.truth.g_I0))
        g_ff.append(angle_deg(ff.g_I0, result.truth.g_I0))
    assert len(g_ff) >= 18
    # measured with V1_01's biases on 18 windows (2 refused before the refinement): linear
    # median 4.32° -> FF 1.55° (17 of 18 improved; issue 14's sample: 2.54° -> 1.84°, earlier
    # ones 3.8° -> 1.9°, 2.8° -> 2.5°). The emulator's per-frame pose and focal errors bound
    # what any refinement of its points can reach (with the sample's own TUM-VI residual
    # biases the linear stage is already at 0.82° and FF's refinement ends at 1.97°).
    assert np.median(g_ff) < np.median(g_lin)
    assert np.mean(np.array(g_ff) < np.array(g_lin)) >= 0.6


def test_ff_uses_the_imu_as_well_as_the_linear_solve_at_the_noise_floor(room1):
    # room1's IMU regenerated with its noise but without biases (the images are shared): with
    # the biases pinned at their (zero) truth, FF's refined gravity is as good as the linear
    # solve's; with the default bias priors it pays for estimating b_a and b_g in 0.5 s.
    # Measured on these 20 windows: linear 0.054 deg, FF pinned 0.052 deg, FF default 0.096 deg.
    import copy

    from ffinit_core.models.emulator import Emulator
    from ffinit_core.pipeline import initialize
    from ffinit_core.sim.generate import spec_imu

    seq, _ = room1
    spec = copy.deepcopy(seq.spec)
    spec["imu"].update(initial_bias=False, bias_walk=False)
    noisy = copy.copy(seq)
    noisy.imu = spec_imu(spec, seq.root.parent).imu
    model = Emulator(noisy, "perfect", cache_frames=128)
    times = seq.t0_ns + (np.linspace(2.0, 29.0, 20) * 1e9).astype(np.int64)
    pinned = InitConfig.for_dataset("tumvi", model="perfect").replace(
        prior_bg_sigma=1e-4, prior_ba_sigma=1e-4
    )
    default = InitConfig.for_dataset("tumvi", model="perfect")
    g_lin, g_pin, g_def = [], [], []
    for t in times:
        a = initialize(noisy, int(t), pinned, model=model)
        b = initialize(noisy, int(t), default, model=model)
        g_lin.append(a.errors["gravity_deg_linear"])
        g_pin.append(a.errors["gravity_deg_refined"])
        g_def.append(b.errors["gravity_deg_refined"])
    med_lin, med_pin, med_def = np.median(g_lin), np.median(g_pin), np.median(g_def)
    assert med_pin < 1.1 * med_lin
    assert med_def > med_pin  # estimating the biases costs accuracy in 0.5 s
