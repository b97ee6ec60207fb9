"""Marginal covariance of the newest keyframe state (DESIGN.md §5, failure category ``cov``).

gtsam's Marginals of the refined problem, joint over X(N-1), V(N-1), B(N-1), reordered to
orientation, position (both in the body frame, gtsam's Pose3 tangent), velocity, b_g, b_a.
gtsam orders a ConstantBias as [b_a, b_g]; the result swaps them.
"""

from __future__ import annotations

import gtsam
import numpy as np

from ffinit_core.init import viba
from ffinit_core.init.config import InitConfig
from ffinit_core.init.records import CovarianceResult, Failure, RefinedSolution

#: joint-marginal columns (pose rot 0-2, pose trans 3-5, vel 6-8, b_a 9-11, b_g 12-14)
#: -> orientation, position, velocity, b_g, b_a
_ORDER = np.r_[0:9, 12:15, 9:12]


def newest_covariance(refined: RefinedSolution, config: InitConfig) -> CovarianceResult | Failure:
    """15x15 covariance times config.covariance_inflation, or cov.singular."""
    if refined.graph is None or refined.values is None:
        return Failure("cov", "cov.singular", "the refined solution carries no factor graph")
    n = int(refined.R_G_Ii.shape[0]) - 1
    keys = [viba.X(n), viba.V(n), viba.B(n)]
    try:
        marginals = gtsam.Marginals(refined.graph, refined.values)
        joint = marginals.jointMarginalCovariance(gtsam.KeyVector(keys)).fullMatrix()
    except (RuntimeError, IndexError, ValueError) as exc:  # gtsam: indeterminant system
        return Failure("cov", "cov.singular", f"marginal covariance failed: {exc}")
    cov = np.asarray(joint)[np.ix_(_ORDER, _ORDER)]
    cov = 0.5 * (cov + cov.T) * float(config.covariance_inflation)
    if not np.all(np.isfinite(cov)):
        return Failure("cov", "cov.singular", "marginal covariance is not finite")
    smallest = float(np.linalg.eigvalsh(cov).min())
    if smallest <= 0.0:
        return Failure(
            "cov",
            "cov.singular",
            f"marginal covariance is not positive definite (smallest eigenvalue {smallest:.3g})",
            smallest,
            0.0,
        )
    return CovarianceResult(cov)
