"""Hand-made attempts (stage records built from a known truth) for the app's tests.

``fake_attempt`` builds the records a successful (or failing) FF attempt reports, from a
random scene seen by N keyframes: the pixels are true projections of the points, so the
fake is a consistent attempt whose counts (samples, inliers, regions) are known exactly.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from ffinit_core.init.linear import gravity_aligned_rotation
from ffinit_core.init.records import (
    Check,
    CovarianceResult,
    Excitation,
    Failure,
    InitResult,
    LinearSolution,
    LinearSystem,
    Preintegration,
    RansacResult,
    RefinedSolution,
    Regions,
    Samples,
    Truth,
    Window,
)
from ffinit_core.models.base import Prediction

W, H = 64, 48
K = np.array([[50.0, 0, W / 2], [0, 50.0, H / 2], [0, 0, 1]])


def fake_sequence(t0_ns: int = 1_000_000_000) -> SimpleNamespace:
    R_I_C = np.array([[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]])  # camera looking along IMU x
    calib = SimpleNamespace(R_I_C=R_I_C, p_I_C=np.array([0.01, 0.02, 0.0]))
    frames = SimpleNamespace(t_ns=t0_ns + np.arange(0, 60) * 50_000_000)  # 3 s at 20 Hz
    return SimpleNamespace(name="fake", t0_ns=t0_ns, calib=calib, dataset="tumvi", frames=frames)


def fake_initialize(sequence, t_new_ns, config, model=None, observers=(), cancel=None):
    """Stand-in for pipeline.initialize: reports a fake attempt built from the config.

    grid_n sets the regions, keyframes the keyframe count; K < 30 fails like too few
    samples (obs.few_samples), as the real sampling stage would.
    """
    fail = None
    K = config.sampling.K
    if K < 30:
        fail = Failure("obs", "obs.few_samples", f"{K * 4} samples < 50", K * 4, 50)
    n_kf, n = config.window.keyframes, config.refine.grid_n
    stages = fake_attempt(n_kf=n_kf, n=n, fail=fail, t_new_ns=t_new_ns)
    result = stages[-1][1]
    result.params = config.to_dict()
    result.method = config.method
    for stage, record in stages:
        for obs in observers:
            obs.on_stage(stage, record)
    return result


def fake_grid() -> SimpleNamespace:
    return SimpleNamespace(K=K, width=W, height=H)


def fake_attempt(
    n_kf: int = 5,
    n: int = 3,
    per_frame: int = 20,
    outliers_per_frame: int = 4,
    fail: Failure | None = None,
    t_new_ns: int = 3_000_000_000,
    seed: int = 0,
) -> list[tuple[str, object]]:
    """(stage, record) pairs in STAGES order; fail=None gives a successful attempt."""
    rng = np.random.default_rng(seed)
    t_ns = t_new_ns - np.linspace(0.5e9, 0, n_kf).astype(np.int64)
    window = Window(
        t_new_ns,
        int(t_ns[0]),
        np.arange(n_kf),
        t_ns,
        25.0,
        images=rng.integers(0, 255, (n_kf, H, W), dtype=np.uint8),
    )
    pts = np.stack(
        [
            rng.uniform(-1, 1, (n_kf, H, W)),
            rng.uniform(-1, 1, (n_kf, H, W)),
            rng.uniform(2, 4, (n_kf, H, W)),
        ],
        axis=-1,
    ).astype(np.float32)
    conf = np.full((n_kf, H, W), 2.0, np.float32)
    conf[:, 0, 0] = 0.0  # one invalid cell per frame
    prediction = Prediction(pts, conf, "emulator:perfect", {"true_scale": 2.0})
    frame = np.repeat(np.arange(1, n_kf), per_frame)
    M = len(frame)
    pixel = np.stack([rng.uniform(0, W, M), rng.uniform(0, H, M)], 1)
    uv = (pixel - K[:2, 2]) / K[0, 0]
    depth = rng.uniform(2, 4, M)
    points = np.column_stack([uv * depth[:, None], depth])
    samples = Samples(frame, pixel, uv, points, np.full(M, 2.0))
    inlier = np.ones(M, bool)
    for i in range(1, n_kf):
        inlier[np.flatnonzero(frame == i)[:outliers_per_frame]] = False
    sv = np.array([50.0, 20, 10, 5, 2, 1, 0.5])
    system = LinearSystem(
        np.zeros((2 * M, 7)), np.zeros(2 * M), np.ones(2 * M), sv, sv[:4], 100.0, 50.0, 7
    )
    ransac = RansacResult(inlier, float(inlier.mean()), 37, float(inlier.sum()))
    g_true = np.array([0.0, 0.3, 9.81])
    g_true *= 9.81 / np.linalg.norm(g_true)
    R_G_Ii = np.repeat(np.eye(3)[None], n_kf, 0)
    p_G_Ii = np.column_stack([np.linspace(0, 0.5, n_kf), np.zeros(n_kf), np.zeros(n_kf)])
    v = np.tile([1.0, 0, 0], (n_kf, 1))
    linear = LinearSolution(
        2.05, np.array([1.0, 0, 0]), np.array([0.0, 0.0, 9.81]), np.eye(3), R_G_Ii, p_G_Ii, v, 0.01
    )
    truth = Truth(2.0, np.array([1.0, 0, 0]), g_true, R_G_Ii, p_G_Ii * 1.01)
    sel = points[inlier]
    regions = Regions(
        n,
        sel.mean(0),
        np.array([[1.0, 0, 0], [0, 1.0, 0]]),
        np.array([[-1.5, 1.5], [-1.2, 1.2]]),
        rng.integers(0, n * n, len(sel)),
    )
    truth.path_G = np.column_stack([np.linspace(0, 0.505, 11), np.zeros(11), np.zeros(11)])
    g_refined = np.array([0.0, 0.1, 9.81]) * 9.81 / np.linalg.norm([0, 0.1, 9.81])
    R_G_I0_refined = gravity_aligned_rotation(g_refined)
    refined = RefinedSolution(
        "ff",
        np.linspace(1.95, 2.05, n * n),
        np.repeat(R_G_I0_refined[None], n_kf, 0),
        p_G_Ii,
        v,
        np.zeros(3),
        np.zeros(3),
        np.array([1.0, 0, 0]),
        g_refined,
        12,
        True,
        0.3,
        residual_px_frame=np.r_[np.nan, np.full(n_kf - 1, 0.3)],
        residual_px_region=np.full(n * n, 0.3),
    )
    t_imu = np.linspace(t_ns[0], t_new_ns, 101).astype(np.int64)
    excitation = Excitation(
        int(t_ns[0]), t_new_ns, t_imu, np.full(100, 0.8727), np.full(100, 9.9),
        np.linspace(0.0, 25.0, 101), 0.5, t_ns, t_ns,
    )  # fmt: skip
    checks = [
        Check("obs.low_rotation", "pass", 25.0, 10.0, ">=", "min_rotation", "deg"),
        Check("obs.too_few_samples", "pass", float(M), 50.0, ">=", "min_samples"),
        Check("lin.ransac_inliers", "pass", 0.8, 0.5, ">=", "ransac_min_inliers"),
        Check("nl.residual", "pass", 0.3, 0.55, "<=", "max_reproj_residual", "px"),
        Check("cov.singular", "pass", 1e-6, 0.0, ">"),
    ]
    traces = {"ransac": [(8, 0.7), (37, 0.8)], "refine": [(0, 100.0), (1, 10.0), (2, 9.0)]}
    covariance = CovarianceResult(np.diag(np.linspace(1e-6, 1e-2, 15)))
    linear_info = {"singular_values": sv.tolist(), "cond": 100.0, "cond_block": 50.0}
    errors = {
        "gravity_deg_linear": 1.75,
        "gravity_deg_refined": 1.16,
        "velocity_mps_linear": 0.05,
        "velocity_mps_refined": 0.02,
        "scale_pct_linear": 2.5,
        "scale_pct_refined": 0.4,
    }
    timing = {"sampling": 0.5, "linear": 2.0, "refine": 8.0, "total": 15.0}
    preint = Preintegration(
        np.linspace(0, 0.5, n_kf),
        R_G_Ii,
        np.zeros((n_kf, 3)),
        np.zeros((n_kf, 3)),
        np.zeros(3),
        np.zeros(3),
    )
    common = dict(
        seq="fake", t_new_ns=t_new_ns, t_new_s=t_new_ns / 1e9, method="ff", model="perfect"
    )
    if fail is not None:
        result = InitResult(
            **common,
            success=False,
            failure=fail,
            window=window,
            truth=truth,
            timing_ms={"total": 1.0},
            params={"K": 100},
            excitation=excitation,
            checks=[
                Check(fail.reason, "fail", fail.measured, fail.threshold, ">="),
                Check("nl.residual", "not reached", direction="<="),
            ],
        )
        return [("window", window), ("preintegration", preint), ("result", result)]
    result = InitResult(
        **common,
        success=True,
        failure=None,
        window=window,
        linear=linear,
        refined=refined,
        truth=truth,
        errors=errors,
        timing_ms=timing,
        params={"K": 100, "min_rotation": 10.0, "max_reproj_residual": 0.55, "grid": n},
        checks=checks,
        excitation=excitation,
        traces=traces,
        covariance=covariance,
        linear_info=linear_info,
    )
    return [
        ("window", window),
        ("preintegration", preint),
        ("prediction", prediction),
        ("samples", samples),
        ("linear_system", system),
        ("ransac", ransac),
        ("linear_solution", linear),
        ("regions", regions),
        ("refined", refined),
        ("result", result),
    ]


def test_fake_attempt_is_consistent():
    """The fake's sampled points lie on their pixel rays and its inlier mask is as built."""
    stages = dict(fake_attempt(per_frame=20, outliers_per_frame=4))
    s = stages["samples"]
    reproj = s.points_C0[:, :2] / s.points_C0[:, 2:] * K[0, 0] + K[:2, 2]
    assert np.allclose(reproj, s.pixel)
    assert int(stages["ransac"].inlier_mask.sum()) == 4 * (20 - 4)
