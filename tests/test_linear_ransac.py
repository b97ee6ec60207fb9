"""RANSAC, sampling and the linear acceptance checks on constructed data with known truth."""

from __future__ import annotations

import numpy as np
from test_linear import make_case

from ffinit_core.init.acceptance import check_linear
from ffinit_core.init.linear import build_linear_system, linear_solution, solve_system
from ffinit_core.init.ransac import draw_subsets, run_ransac, run_ransac_loop
from ffinit_core.init.records import Failure
from ffinit_core.init.sampling import patch_edges, sample_points
from ffinit_core.models.base import Prediction
from ffinit_core.options import InitConfig

CFG = InitConfig()


def angle_deg(a, b):
    c = np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b)
    return float(np.degrees(np.arccos(np.clip(c, -1, 1))))


def _ransac_case(seed, outlier_ratio, cfg):
    samples, preint, calib, truth = make_case(K=100, seed=seed, outlier_ratio=outlier_ratio)
    system = build_linear_system(samples, preint, calib, cfg)
    return samples, system, truth, run_ransac(system, samples, cfg)


def test_ransac_rejects_thirty_percent_gross_outliers():
    # 30 % outliers: a clean hypothesis of 10 samples x 4 frames has probability 0.7^40 ~ 6e-7,
    # so this needs small subsets: 2 per frame (0.7^8 ~ 6 %, ~11 clean ones in 200).
    cfg = CFG.replace(ransac_samples_per_frame=2)
    for seed in range(4):
        samples, system, truth, res = _ransac_case(seed, 0.3, cfg)
        assert not isinstance(res, Failure)
        true_in = ~truth["outliers"]
        assert (res.inlier_mask & true_in).sum() / true_in.sum() >= 0.95
        x = solve_system(system, res.inlier_mask, 9.81)
        err_ransac = angle_deg(x[4:], truth["x"][4:])
        assert err_ransac < 0.5
        # without RANSAC the same data give a visibly worse gravity
        err_all = angle_deg(solve_system(system, None, 9.81)[4:], truth["x"][4:])
        assert err_all > 10 * max(err_ransac, 0.01)


def test_default_ransac_subsets_and_outlier_rate():
    # the default 10 samples per frame copes with 10 % outliers ...
    for seed in range(3):
        samples, system, truth, res = _ransac_case(seed, 0.1, CFG)
        true_in = ~truth["outliers"]
        assert (res.inlier_mask & true_in).sum() / true_in.sum() >= 0.95
        assert angle_deg(solve_system(system, res.inlier_mask, 9.81)[4:], truth["x"][4:]) < 0.5
    # ... but finds no clean subset at 30 %: it refuses instead of returning a wrong answer
    samples, system, truth, res = _ransac_case(0, 0.3, CFG)
    assert isinstance(res, Failure) and res.reason == "lin.ransac_inliers"


def test_batched_ransac_equals_plain_loop():
    samples, preint, calib, _ = make_case(K=50, seed=5, outlier_ratio=0.3)
    system = build_linear_system(samples, preint, calib, CFG)
    for select in ("inliers", "residual"):
        cfg = CFG.replace(ransac_select=select, ransac_iterations=60, ransac_samples_per_frame=2)
        a = run_ransac(system, samples, cfg)
        b = run_ransac_loop(system, samples, cfg)
        np.testing.assert_array_equal(a.inlier_mask, b.inlier_mask)
        assert a.iterations == b.iterations
        assert a.inlier_ratio == b.inlier_ratio > 0.6


def test_ransac_early_stop_and_determinism():
    samples, preint, calib, _ = make_case(K=50, seed=2)  # noise-free: all inliers
    system = build_linear_system(samples, preint, calib, CFG)
    a = run_ransac(system, samples, CFG)
    assert a.iterations == 1 and a.inlier_ratio == 1.0
    # same seed -> same subsets; another seed -> other subsets
    s0 = draw_subsets(samples.frame, 20, 10, seed=0)
    np.testing.assert_array_equal(s0, draw_subsets(samples.frame, 20, 10, seed=0))
    assert not np.array_equal(s0, draw_subsets(samples.frame, 20, 10, seed=1))
    # exactly 10 per frame and nothing from elsewhere
    for f in np.unique(samples.frame):
        assert np.all(s0[:, samples.frame == f].sum(axis=1) == 10)


def test_ransac_fails_below_min_inlier_ratio():
    samples, preint, calib, _ = make_case(K=50, seed=1, outlier_ratio=0.7)
    system = build_linear_system(samples, preint, calib, CFG)
    res = run_ransac(system, samples, CFG)
    assert isinstance(res, Failure)
    assert res.category == "lin" and res.reason == "lin.ransac_inliers"
    assert res.measured < res.threshold == 0.5
    assert "%" in res.message


def test_acceptance_checks():
    samples, preint, calib, truth = make_case(K=50, seed=1)
    system = build_linear_system(samples, preint, calib, CFG)
    sol = linear_solution(truth["x"], preint)
    assert check_linear(sol, system, None, CFG) is None
    # a wrong scale leaves large residuals: lin.residual with the measured value
    bad = linear_solution(truth["x"] * np.r_[3.0, np.ones(6)], preint)
    fail = check_linear(bad, system, None, CFG)
    assert fail.reason == "lin.residual" and fail.measured > fail.threshold
    # a gravity of the wrong length: lin.gravity_norm
    x = truth["x"].copy()
    x[4:] *= 1.01
    fail = check_linear(
        linear_solution(x, preint), system, None, CFG.replace(max_linear_residual=1e9)
    )
    assert fail.reason == "lin.gravity_norm"
    assert abs(fail.measured - 0.0981) < 1e-6


class _Grid:
    """A tiny ideal pinhole with the PinholeGrid unproject contract."""

    def __init__(self, w, h, f):
        self.width, self.height, self.fx, self.fy, self.cx, self.cy = w, h, f, f, w / 2, h / 2

    def unproject(self, px):
        px = np.asarray(px, float)
        return np.column_stack(
            [(px[:, 0] - self.cx) / self.fx, (px[:, 1] - self.cy) / self.fy, np.ones(len(px))]
        )


def _prediction(n=3, h=40, w=60, seed=0):
    rng = np.random.default_rng(seed)
    conf = rng.uniform(1.0, 3.0, (n, h, w)).astype(np.float32)
    pts = rng.normal(0, 1, (n, h, w, 3)).astype(np.float32)
    return Prediction(pts, conf, "test")


def test_sampling_takes_best_valid_cell_of_each_patch():
    pred = _prediction()
    grid = _Grid(60, 40, 50.0)
    cfg = CFG.replace(K=12, conf_threshold=1.5, min_samples=1)
    s = sample_points(pred, grid, cfg)
    xs, ys = patch_edges(40, 60, 12)
    assert len(xs) - 1 == 4 and len(ys) - 1 == 3  # ceil(sqrt 12) x ceil(12/4)
    assert set(np.unique(s.frame)) == {1, 2}  # frame 0 skipped
    # brute force: highest confidence of every patch
    for f in (1, 2):
        got = {(int(p[1]), int(p[0])) for p in s.pixel[s.frame == f]}
        want = set()
        for a in range(3):
            for b in range(4):
                blk = pred.conf[f, ys[a] : ys[a + 1], xs[b] : xs[b + 1]]
                blk = np.where(blk >= 1.5, blk, -np.inf)
                if np.isfinite(blk.max()):
                    r, c = np.unravel_index(np.argmax(blk), blk.shape)
                    want.add((ys[a] + r, xs[b] + c))
        assert got == want
    # the sample carries that cell's point, confidence and normalized coordinates
    f, (u, v) = s.frame[0], s.pixel[0].astype(int)
    np.testing.assert_allclose(s.points_C0[0], pred.points_C0[f, v, u], rtol=1e-6)
    assert s.conf[0] == pred.conf[f, v, u]
    np.testing.assert_allclose(s.uv[0], [(u - 30) / 50.0, (v - 20) / 50.0])


def test_sampling_too_few_and_invalid_cells():
    pred = _prediction()
    pred.conf[:, :, :] = 0.0
    pred.conf[1, 5, 5] = 2.0  # one valid cell in frame 1
    pred.conf[0] = 5.0  # frame 0 never counts
    s = sample_points(pred, _Grid(60, 40, 50.0), CFG.replace(K=12))
    assert isinstance(s, Failure) and s.reason == "obs.too_few_samples"
    assert s.category == "obs" and s.measured == 1 and s.threshold == CFG.accept.min_samples
    # non-finite points under a positive confidence are dropped
    pred = _prediction()
    pred.points_C0[1] = np.nan
    s = sample_points(pred, _Grid(60, 40, 50.0), CFG.replace(K=12, min_samples=1))
    assert set(np.unique(s.frame)) == {2}


def test_sampling_caps_at_K_per_frame():
    pred = _prediction(h=50, w=50)
    s = sample_points(pred, _Grid(50, 50, 40.0), CFG.replace(K=7, min_samples=1))
    # 3 x 3 patches, 7 kept per frame: the most confident patch winners
    for f in (1, 2):
        assert np.sum(s.frame == f) == 7


def test_sampling_ignores_nan_confidences():
    pred = _prediction()
    grid = _Grid(60, 40, 50.0)
    cfg = CFG.replace(K=12, conf_threshold=1.5, min_samples=1)
    clean = sample_points(pred, grid, cfg)
    r, c = np.unravel_index(np.argmin(pred.conf[1]), pred.conf[1].shape)
    pred.conf[1, r, c] = np.nan  # a NaN cell: its patch still gives its best valid cell
    with_nan = sample_points(pred, grid, cfg)
    np.testing.assert_array_equal(clean.pixel, with_nan.pixel)


def test_small_batches_for_many_samples_give_the_same_result(monkeypatch):
    """Many samples shrink RANSAC's batches (cancellation between them within a second);
    the result is the plain loop's whatever the batch size, and progress sees every batch."""
    import ffinit_core.init.ransac as ransac_mod

    samples, preint, calib, _ = make_case(K=50, seed=5, outlier_ratio=0.3)
    system = build_linear_system(samples, preint, calib, CFG)
    cfg = CFG.replace(ransac_iterations=60, ransac_samples_per_frame=2)
    ref = run_ransac_loop(system, samples, cfg)
    monkeypatch.setattr(ransac_mod, "_CHUNK_PAIRS", 3 * len(samples))  # 3 per batch
    seen = []
    res = run_ransac(system, samples, cfg, progress=lambda n, r: seen.append((n, r)))
    np.testing.assert_array_equal(res.inlier_mask, ref.inlier_mask)
    assert res.iterations == ref.iterations
    assert [n for n, _ in seen] == sorted({min(k, ref.iterations) for k in range(3, 63, 3)})
    assert all(0.0 <= r <= 1.0 for _, r in seen)
