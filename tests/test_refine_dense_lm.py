"""The dense Levenberg-Marquardt (init/dense_lm.py on init/ff_problem.py) against gtsam's
LevenbergMarquardtOptimizer on the same FF VI-BA (refine_ff(solver="gtsam"), the reference).

The truth here is gtsam's optimizer: the dense solver reproduces its rules, so both must
stop at the same iteration with the same optimum (1e-6 relative, DESIGN.md / issue 16) and
the same covariance of the newest state. The windows are room1 attempts with the emulated
VGGT (outliers: the Cauchy loss is active), the inputs of refine_ff taken from the
pipeline's own stage records.
"""

from __future__ import annotations

import numpy as np
import pytest

from ffinit_core.camera import model_grid_for
from ffinit_core.init.covariance import newest_covariance
from ffinit_core.init.records import RefinedSolution
from ffinit_core.init.refine_ff import refine_ff
from ffinit_core.options import InitConfig
from ffinit_core.pipeline import initialize
from ffinit_core.types import NS_PER_S

REL = 1e-6
TIMES_S = (6.0, 12.5, 21.3, 33.7)


class _Records:
    def __init__(self):
        self.by_stage = {}

    def on_stage(self, stage, record):
        self.by_stage[stage] = record


def _refine_inputs(seq, t_s: float, cfg: InitConfig):
    rec = _Records()
    res = initialize(seq, seq.t0_ns + int(t_s * NS_PER_S), cfg, observers=(rec,))
    st = rec.by_stage
    assert "regions" in st, res.failure
    samples = st["samples"]
    if "ransac" in st:
        samples = samples.subset(st["ransac"].inlier_mask)
    args = (res.window, st["preintegration"], samples, st["linear_solution"], st["regions"])
    return args + (cfg, seq.calib, model_grid_for(seq))


def _close(a, b, what: str) -> None:
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = np.maximum(np.abs(b), 1e-3)
    worst = float(np.max(np.abs(a - b) / scale))
    assert worst <= REL, f"{what}: relative difference {worst:.2e}"


@pytest.fixture(scope="module")
def room1():
    from ffinit_core.session import load_sequence

    return load_sequence("room1")


@pytest.mark.parametrize("t_s", TIMES_S)
def test_dense_lm_reaches_gtsams_optimum_at_the_same_iteration(room1, t_s):
    cfg = InitConfig.for_dataset(room1.dataset, method="ff", model="vggt")
    args = _refine_inputs(room1, t_s, cfg)
    trace_dense, trace_ref = [], []
    dense = refine_ff(*args, solver="dense", on_iteration=lambda i, c: trace_dense.append((i, c)))
    ref = refine_ff(*args, solver="gtsam", on_iteration=lambda i, c: trace_ref.append((i, c)))
    assert isinstance(dense, RefinedSolution) and isinstance(ref, RefinedSolution)
    assert dense.iterations == ref.iterations
    assert dense.converged == ref.converged
    for name in ("g_I0", "v_I0", "scales", "b_g", "b_a", "R_G_Ii", "p_G_Ii", "v_G_Ii"):
        _close(getattr(dense, name), getattr(ref, name), name)
    _close(dense.mean_residual_px, ref.mean_residual_px, "mean_residual_px")
    # the debugger's evidence: the cost per iteration (gtsam's iterationHook) and the mean
    # residual of every keyframe and region
    assert [i for i, _ in trace_dense] == [i for i, _ in trace_ref] and len(trace_ref) > 1
    _close([c for _, c in trace_dense], [c for _, c in trace_ref], "cost per iteration")
    for name in ("residual_px_frame", "residual_px_region"):
        a, b = getattr(dense, name), getattr(ref, name)
        assert np.array_equal(np.isnan(a), np.isnan(b)), name
        _close(a[~np.isnan(a)], b[~np.isnan(b)], name)
    # the covariance from the dense solver's information = gtsam's linearization of its graph
    c_dense, c_ref = newest_covariance(dense, cfg), newest_covariance(ref, cfg)
    _close(c_dense.matrix, c_ref.matrix, "covariance")
    # and the dense information is the graph's own Hessian at the dense optimum
    assert dense.information is not None
    dense.information = None  # covariance.py now linearizes the gtsam graph itself
    _close(newest_covariance(dense, cfg).matrix, c_dense.matrix, "graph vs dense information")
