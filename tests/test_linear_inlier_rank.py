"""check_rank on the RANSAC inlier rows (core review): a full-rank system whose inliers
span only one keyframe besides keyframe 0 is rank 4 and must be refused."""

from __future__ import annotations

import numpy as np
from test_linear import CFG, _generic_points, make_case

from ffinit_core.init.linear import build_linear_system, check_rank


def test_inliers_from_a_single_frame_are_rank_deficient():
    samples, preint, calib, _ = make_case(n_frames=4, K=60, seed=0)
    system = build_linear_system(_generic_points(samples, 0), preint, calib, CFG)
    assert check_rank(system, CFG) is None
    one_frame = samples.frame == 1
    fail = check_rank(system, CFG, one_frame)
    assert fail is not None and fail.reason == "lin.rank_deficient"
    assert fail.measured == 4 and fail.threshold == 7 and "RANSAC inliers" in fail.message
    assert check_rank(system, CFG, np.ones(len(samples), dtype=bool)) is None
