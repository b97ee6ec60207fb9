"""Acceptance checks of a refined solution (DESIGN.md §5: failure category ``nl``).

Each refusal names the check, the measured value and its threshold, so a user sees at once
which check failed and by how much.
"""

from __future__ import annotations

import numpy as np

from ffinit_core.init import checks
from ffinit_core.init.records import Failure, RefinedSolution
from ffinit_core.options import InitConfig


def check_refined(
    refined: RefinedSolution, config: InitConfig, *,
    max_iterations: tuple[int, str] | None = None, residual_gate: bool = True,
) -> Failure | None:  # fmt: skip
    """nl.not_converged, nl.residual or nl.scale_spread; None when the solution passes.
    max_iterations: (cap, option name) when a method caps its solver with an option of its
    own (Dong-Si: OpenVINS's); residual_gate False: no nl.residual (a method OpenVINS runs
    without it)."""
    limit, option = (config.refine.lm_max_iterations, "lm_max_iterations")
    if max_iterations is not None:
        limit, option = max_iterations
    fail = checks.gate(
        "nl.not_converged",
        refined.iterations,
        limit,
        lambda: (
            f"Levenberg-Marquardt did not converge in {refined.iterations} iterations "
            f"(limit {limit})"
        ),
        passed=bool(refined.converged),
        option=option,
    )
    if fail is not None:
        return fail
    residual = float(refined.mean_residual_px)
    max_px = config.accept.max_reproj_residual_px
    if residual_gate:
        fail = checks.gate(
            "nl.residual",
            residual,
            max_px,
            lambda: f"mean reprojection residual {residual:.3f} px > {max_px} px",
        )
        if fail is not None:
            return fail
    spread = float(np.std(refined.scales))
    max_std = config.accept.max_scale_std
    return checks.gate(
        "nl.scale_spread",
        spread,
        max_std,
        lambda: f"std of the regional scales {spread:.3f} > {max_std}",
    )
