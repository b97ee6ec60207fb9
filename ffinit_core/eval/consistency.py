"""Is an initializer's covariance honest? NEES of its newest state against the truth (issue 25).

For a successful attempt, the normalized estimation error squared of each block of the newest
keyframe's state, eᵀ C⁻¹ e with C from the attempt's 15x15 covariance
(``CovarianceResult.matrix``: orientation, position, velocity, b_g, b_a; orientation as
R = R̂ Exp(δθ)). The blocks are taken in the body frame, where neither the initializer's yaw
nor its origin enters (no alignment to the truth):

- gravity (2 dof): the up direction in the body frame, û = R̂ᵀ e_z; e = Eᵀ (u − û) on an
  orthonormal basis E of the plane ⊥ û, C = Eᵀ [û]× Σ_θθ [û]×ᵀ E (δu ≈ [û]× δθ);
- velocity (3 dof): w = Rᵀ v; e = w − ŵ, C = J Σ_(θ,v) Jᵀ with J = [[ŵ]×, R̂ᵀ];
- b_g, b_a (3 dof each): e = b − b̂, C the block.

A consistent estimator has E[NEES] = dof. Over N windows the mean NEES / dof is the factor
its variances would need (OpenVINS multiplies them by ``init_dyn_inflation_*``: orientation
10, velocity 100, b_g 10, b_a 100); ``band`` gives the two-sided 95 % interval of the mean
of N χ²(dof) draws.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.stats import chi2

#: block -> degrees of freedom
DOF = {"gravity": 2, "velocity": 3, "b_g": 3, "b_a": 3}
BLOCKS = tuple(DOF)
#: OpenVINS's variance factors for the blocks (config/*/estimator_config.yaml,
#: init_dyn_inflation_{ori,vel,bg,ba}; the gravity direction is the orientation's)
OPENVINS_FACTOR = {"gravity": 10.0, "velocity": 100.0, "b_g": 10.0, "b_a": 100.0}


@dataclass
class NewestTruth:
    """The true newest state in the dataset's gravity-aligned world (z up): R_G_I [3,3],
    v_G_I [3], b_g [3], b_a [3]."""

    R_G_I: np.ndarray
    v_G_I: np.ndarray
    b_g: np.ndarray
    b_a: np.ndarray


def newest_truth(sequence: Any, t_ns: int) -> NewestTruth | None:
    """The sequence's ground truth at t_ns, or None without a truth with biases there."""
    gt = getattr(sequence, "gt", None)
    if gt is None or not gt.contains(np.array([int(t_ns)])):
        return None
    biases = gt.biases(int(t_ns))
    if biases is None:
        return None
    t = np.array([int(t_ns)], np.int64)
    return NewestTruth(
        R_G_I=gt.rotation(t).as_matrix()[0],
        v_G_I=np.asarray(gt.velocity(t), float).reshape(3),
        b_g=np.asarray(biases[0], float).reshape(3),
        b_a=np.asarray(biases[1], float).reshape(3),
    )


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _quadratic(e: np.ndarray, C: np.ndarray) -> float:
    try:
        return float(e @ np.linalg.solve(C, e))
    except np.linalg.LinAlgError:
        return float("nan")


def nees(result: Any, truth: NewestTruth | None) -> dict[str, float] | None:
    """NEES per block (module doc) of a successful InitResult's newest state, or None when
    it has no refined state, covariance or truth."""
    ref, cov = getattr(result, "refined", None), getattr(result, "covariance", None)
    if ref is None or cov is None or truth is None:
        return None
    S = np.asarray(cov.matrix, float)
    R_hat = np.asarray(ref.R_G_Ii, float)[-1]
    v_hat = np.asarray(ref.v_G_Ii, float)[-1]
    R, v = np.asarray(truth.R_G_I, float), np.asarray(truth.v_G_I, float)
    u_hat, u = R_hat[2], R[2]  # R^T e_z: the third row
    basis = np.linalg.svd(u_hat[None, :])[2][1:].T  # [3,2] orthonormal, ⊥ û
    J = basis.T @ _skew(u_hat)
    out = {"gravity": _quadratic(basis.T @ (u - u_hat), J @ S[0:3, 0:3] @ J.T)}
    w_hat, w = R_hat.T @ v_hat, R.T @ v
    Jv = np.hstack([_skew(w_hat), R_hat.T])
    idx = np.r_[0:3, 6:9]
    out["velocity"] = _quadratic(w - w_hat, Jv @ S[np.ix_(idx, idx)] @ Jv.T)
    b_g = np.asarray(ref.b_g, float).reshape(-1, 3)[-1]
    b_a = np.asarray(ref.b_a, float).reshape(-1, 3)[-1]
    out["b_g"] = _quadratic(truth.b_g - b_g, S[9:12, 9:12])
    out["b_a"] = _quadratic(truth.b_a - b_a, S[12:15, 12:15])
    return out


def band(n: int, dof: int, level: float = 0.95) -> tuple[float, float]:
    """Two-sided interval of the mean of n χ²(dof) values (n·mean ~ χ²(n·dof))."""
    a = (1.0 - level) / 2.0
    return chi2.ppf(a, n * dof) / n, chi2.ppf(1.0 - a, n * dof) / n


@dataclass
class BlockStats:
    """One method's NEES of one block over its windows."""

    n: int
    mean: float
    median: float
    dof: int
    low: float
    high: float
    #: fraction of windows above χ²_dof(0.95) (5 % when consistent)
    above_95: float

    @property
    def needed_factor(self) -> float:
        """The variance factor that makes the mean NEES equal its dof."""
        return self.mean / self.dof

    @property
    def consistent(self) -> bool:
        return self.low <= self.mean <= self.high


def block_stats(values: list[float], block: str) -> BlockStats | None:
    """Statistics of the finite values, or None without any."""
    x = np.array([v for v in values if v is not None and math.isfinite(v)], float)
    if x.size == 0:
        return None
    dof = DOF[block]
    low, high = band(x.size, dof)
    above = float(np.mean(x > chi2.ppf(0.95, dof)))
    return BlockStats(int(x.size), float(x.mean()), float(np.median(x)), dof, low, high, above)


#: attempts.csv column of each block
COLUMN = {"gravity": "nees_gravity", "velocity": "nees_velocity", "b_g": "nees_bg",
          "b_a": "nees_ba"}  # fmt: skip


def method_stats(attempts: list[Any], method: str) -> dict[str, BlockStats | None]:
    """Per block, the NEES of a method's successful attempts (rows of attempts.csv)."""
    rows = [a for a in attempts if a.method == method and a.success]
    return {b: block_stats([getattr(a, COLUMN[b]) for a in rows], b) for b in BLOCKS}


def consistency_markdown(attempts: list[Any], methods: list[str], label: Any = str) -> str:
    """consistency.md: per method and block the mean NEES against its χ² expectation and
    the variance factor that would make it consistent, beside OpenVINS's."""
    lines = [
        "# Consistency of the initializers' covariances (NEES)",
        "",
        "NEES = eᵀ C⁻¹ e of the newest keyframe's state against the ground truth, per block,",
        "over each method's successful attempts (one per initialized segment), C from the",
        "attempt's covariance, in the body frame (no alignment): gravity direction (2 dof),",
        "velocity (3), b_g (3), b_a (3). Consistent: mean NEES = dof, inside the 95 % band",
        "of the mean of n χ²(dof) draws, and 5 % of the windows above χ²_dof(95 %). Needed",
        "factor = mean / dof: what the block's variances would have to be multiplied by;",
        "OpenVINS multiplies them by init_dyn_inflation_* (orientation 10, velocity 100,",
        "b_g 10, b_a 100) before its filter uses them, as the tracker does.",
        "",
        "| method | block | windows | mean NEES | dof | 95 % band of the mean | median |"
        " > χ²(95 %) | needed factor | OpenVINS's factor |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m in methods:
        for b, st in method_stats(attempts, m).items():
            if st is None:
                lines.append(f"| {label(m)} | {b} | 0 | – | {DOF[b]} | – | – | – | – |"
                             f" {OPENVINS_FACTOR[b]:g} |")  # fmt: skip
                continue
            lines.append(
                f"| {label(m)} | {b} | {st.n} | {st.mean:.3g} | {st.dof} | "
                f"{st.low:.2f} – {st.high:.2f} | {st.median:.3g} | {100 * st.above_95:.0f} % | "
                f"{st.needed_factor:.3g} | {OPENVINS_FACTOR[b]:g} |"
            )
    return "\n".join(lines) + "\n"
