"""NEES of an initializer's newest state (issue 25) against closed forms.

Truth: errors drawn from the covariance itself give E[NEES] = dof per block (2 for the
gravity direction, 3 for velocity and each bias); halving the covariance doubles it, so the
needed factor reads 2. The states are arbitrary (tilted, yawed, moving) so that a wrong frame
or a missing cross-covariance in the body-frame Jacobians moves the mean.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ffinit_core.eval import consistency as cons

N = 3000


def _estimate(rng):
    A = rng.normal(size=(15, 15))
    # rot, pos, vel, b_g, b_a; anisotropic blocks, so a block read in the wrong frame shows
    scale = np.r_[0.002, 0.01, 0.03, [0.02] * 3, 0.005, 0.03, 0.06, [0.002] * 3, [0.03] * 3]
    cov = (A @ A.T / 15 + np.eye(15)) * np.outer(scale, scale)  # correlated blocks
    R_hat = Rotation.from_euler("zyx", [70, 12, -20], degrees=True).as_matrix()
    v_hat = np.array([0.6, -0.3, 0.2])
    return cov, R_hat, v_hat, np.array([0.01, -0.02, 0.005]), np.array([0.05, 0.0, -0.1])


def _samples(cov, R_hat, v_hat, bg, ba, rng, cov_used=None):
    """NEES of N truths drawn around the estimate: R = R̂ Exp(δθ), v = v̂ + δv, b = b̂ + δb."""
    cov_used = cov if cov_used is None else cov_used
    est = SimpleNamespace(
        refined=SimpleNamespace(R_G_Ii=R_hat[None], v_G_Ii=v_hat[None], b_g=bg, b_a=ba),
        covariance=SimpleNamespace(matrix=cov_used),
    )
    out = {b: [] for b in cons.BLOCKS}
    for d in rng.multivariate_normal(np.zeros(15), cov, size=N):
        truth = cons.NewestTruth(
            R_G_I=R_hat @ Rotation.from_rotvec(d[0:3]).as_matrix(), v_G_I=v_hat + d[6:9],
            b_g=bg + d[9:12], b_a=ba + d[12:15],
        )  # fmt: skip
        for b, x in cons.nees(est, truth).items():
            out[b].append(x)
    return out


def test_errors_drawn_from_the_covariance_have_nees_equal_to_the_dof():
    rng = np.random.default_rng(5)
    values = _samples(*_estimate(rng), rng)
    for b, dof in cons.DOF.items():
        st = cons.block_stats(values[b], b)
        # the mean of N chi2(dof) draws has sd sqrt(2 dof / N): 4 sd
        assert abs(st.mean - dof) < 4 * np.sqrt(2 * dof / N), (b, st.mean)
        assert st.consistent or abs(st.mean - dof) < 0.1
        assert abs(st.above_95 - 0.05) < 0.015, (b, st.above_95)


def test_an_overconfident_covariance_asks_for_its_factor():
    rng = np.random.default_rng(6)
    cov, R_hat, v_hat, bg, ba = _estimate(rng)
    values = _samples(cov, R_hat, v_hat, bg, ba, rng, cov_used=cov / 2)
    for b in cons.BLOCKS:
        st = cons.block_stats(values[b], b)
        assert st.needed_factor == pytest.approx(2.0, rel=0.1), b
        assert not st.consistent


def test_missing_pieces_give_no_nees():
    assert cons.nees(SimpleNamespace(refined=None, covariance=None), None) is None
    assert cons.block_stats([None, float("nan")], "gravity") is None


def test_band_is_the_chi2_interval_of_the_mean():
    from scipy.stats import chi2

    lo, hi = cons.band(1, 3)
    assert lo == pytest.approx(chi2.ppf(0.025, 3)) and hi == pytest.approx(chi2.ppf(0.975, 3))
    lo, hi = cons.band(400, 3)
    assert lo < 3 < hi and hi - lo < 0.5  # narrows as sqrt(1 / n)
