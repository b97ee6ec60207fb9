"""The dense FF problem's cost and normal equations (init/ff_kernel.py's compiled rows)
against gtsam's own evaluation of the same factor graph.

The truth is gtsam: refine_ff's graph (gauge prior, inertial factors, one CustomFactor per
frame with the robust noise model, scale rows) gives ``graph.error`` and, linearized,
``hessian`` in the dense layout. The dense problem must agree at the refined solution and
away from it (a random step), for every robust loss (its rho and its Scalar reweighting) and
a robust parameter other than 1.
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from ffinit_core.camera import model_grid_for
from ffinit_core.init import viba
from ffinit_core.init.refine_ff import refine_ff
from ffinit_core.options import InitConfig
from ffinit_core.pipeline import initialize
from ffinit_core.types import NS_PER_S


class _Records:
    def __init__(self):
        self.by_stage = {}

    def on_stage(self, stage, record):
        self.by_stage[stage] = record


@pytest.fixture(scope="module")
def window_inputs():
    from ffinit_core.session import load_sequence

    seq = load_sequence("room1")
    cfg = InitConfig.for_dataset(seq.dataset, model="vggt")
    rec = _Records()
    res = initialize(seq, seq.t0_ns + int(12.5 * NS_PER_S), cfg, observers=(rec,))
    st = rec.by_stage
    assert "regions" in st, res.failure
    samples = st["samples"].subset(st["ransac"].inlier_mask)
    args = (res.window, st["preintegration"], samples, st["linear_solution"], st["regions"])
    return args, cfg, seq.calib, model_grid_for(seq)


def _gtsam_values(state, n_s_tilde: np.ndarray) -> gtsam.Values:
    values = gtsam.Values(state.values)
    if values.exists(viba.S):
        values.erase(viba.S)
    values.insert(viba.S, n_s_tilde)
    return values


@pytest.mark.parametrize(("loss", "k"), [("cauchy", 1.0), ("cauchy", 2.5), ("huber", 1.345),
                                         ("none", 1.0)])  # fmt: skip
def test_dense_cost_and_normal_equations_are_gtsams(window_inputs, loss, k):
    args, cfg, calib, camera = window_inputs
    cfg = cfg.replace(robust_loss=loss, robust_k=k)
    ref = refine_ff(*args, cfg, calib, camera)
    problem, solution = ref.information.problem, ref.information.state
    ordering = gtsam.Ordering([viba.S, *problem.keys])
    rng = np.random.default_rng(3)
    step = 1e-2 * rng.standard_normal(problem.dim)
    for state in (solution, problem.retract(solution, step)):
        values = _gtsam_values(state, state.s_tilde)
        f_ref = ref.graph.error(values)
        assert problem.error(state) == pytest.approx(f_ref, rel=1e-10)
        H_ref, eta = ref.graph.linearize(values).hessian(ordering)
        H, g, half_bb = problem.linearize(state)
        scale = np.abs(H_ref).max()
        assert np.abs(H - H_ref).max() <= 1e-9 * scale
        assert np.abs(g - eta.reshape(-1)).max() <= 1e-9 * np.abs(eta).max()
        # 0.5 b'b is the cost of the linearized (Gauss-Newton) model at zero: gtsam's cost
        # without the robust loss's curvature correction, so only for the plain loss
        if loss == "none":
            assert half_bb == pytest.approx(f_ref, rel=1e-10)
