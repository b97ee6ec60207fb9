"""Post-checks of the linear stage (DESIGN §5): is the solution worth refining?

The mean weighted residual is taken over the rows that produced the solution (the RANSAC
inliers when RANSAC ran): a large value means the point map and the IMU disagree even after
outlier rejection. | |g| - 9.81 | guards the constrained solve itself.
"""

from __future__ import annotations

import numpy as np

from ffinit_core.init import checks
from ffinit_core.init.linear import mean_weighted_residual
from ffinit_core.init.records import Failure, LinearSolution, LinearSystem


def check_linear(
    solution: LinearSolution, system: LinearSystem, mask: np.ndarray | None, config
) -> Failure | None:
    """Failure lin.residual / lin.gravity_norm / lin.nonfinite, or None when accepted."""
    x = np.concatenate([[solution.scale], solution.v_I0, solution.g_I0])
    if not np.all(np.isfinite(x)):
        return checks.gate(
            "lin.nonfinite", None, None, "linear solution is not finite", passed=False
        )
    res = mean_weighted_residual(system, x, mask)
    max_res = config.accept.max_linear_residual
    fail = checks.gate(
        "lin.residual",
        res,
        max_res,
        lambda: f"mean weighted linear residual {res:.3g} > {max_res:g}",
    )
    if fail is not None:
        return fail
    dg = abs(float(np.linalg.norm(solution.g_I0)) - config.gravity)
    tol = config.accept.gravity_norm_tol
    fail = checks.gate(
        "lin.gravity_norm",
        dg,
        tol,
        lambda: f"| |g| - {config.gravity:g} | = {dg:.3g} > {tol:g} m/s^2",
    )
    if fail is not None:
        return fail
    return checks.gate(
        "lin.negative_scale",
        solution.scale,
        0.0,
        lambda: f"linear scale {solution.scale:.3g} <= 0 (point map behind the cameras?)",
    )
