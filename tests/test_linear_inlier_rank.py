"""Linear-stage regressions from the core review: check_rank on the RANSAC inlier rows (a
full-rank system whose inliers span one keyframe besides keyframe 0 is rank 4 and must be
refused), and the constrained solve started from a λ at Λ_min."""

from __future__ import annotations

import numpy as np
from test_linear import CFG, _generic_points, make_case

from ffinit_core.init.linear import _lambda_eig, _secular_g, build_linear_system, check_rank


def test_inliers_from_a_single_frame_are_rank_deficient():
    samples, preint, calib, _ = make_case(n_frames=4, K=60, seed=0)
    system = build_linear_system(_generic_points(samples, 0), preint, calib, CFG)
    assert check_rank(system, CFG) is None
    one_frame = samples.frame == 1
    fail = check_rank(system, CFG, one_frame)
    assert fail is not None and fail.reason == "lin.rank_deficient"
    assert fail.measured == 4 and fail.threshold == 7 and "RANSAC inliers" in fail.message
    assert check_rank(system, CFG, np.ones(len(samples), dtype=bool)) is None


def test_secular_solve_started_at_the_smallest_eigenvalue_is_still_finite():
    # lam0 from the 6x6 eigenproblem may round up to Λ_min in a near hard case; the polish
    # must not divide by zero there (it returned NaN for g).
    D = np.diag([1.0, 2.0, 3.0])
    for d in (np.array([1e-3, 5.0, 5.0]), np.array([40.0, 5.0, 5.0])):
        g_ref, _ = _secular_g(D, d, 9.81, np.asarray(_lambda_eig(D, d, 9.81)))
        g, _ = _secular_g(D, d, 9.81, np.asarray(1.0))
        assert np.all(np.isfinite(g)) and abs(np.linalg.norm(g) - 9.81) < 1e-9
        np.testing.assert_allclose(g, g_ref, atol=1e-9)
