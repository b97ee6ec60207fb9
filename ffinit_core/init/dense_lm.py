"""Levenberg-Marquardt on small dense problems, step for step as gtsam's optimizer.

The feature-free VI-BA has ~85 unknowns and ~800 residual rows: a dense normal-equation
solve costs microseconds, and what gtsam spends on graph bookkeeping, elimination trees and
Python callbacks per iteration is most of its time (docs/refinement.md). This module is
the LM *loop* only; a problem supplies its linearization, cost and retraction.

gtsam 4.3's ``LevenbergMarquardtOptimizer`` (legacy linear solvers, ``setDiagonalDamping``,
fixed lambda factor), reproduced rule for rule so that the same problem takes the same
steps and stops at the same iteration (tests compare the two on gtsam graphs):

* outer iteration at x: linearize, the model ``L(d) = 0.5 ||A d - b||^2`` (whitened), i.e.
  ``H = A'A``, ``g = A'b``, ``L(0) = 0.5 b'b``; damping ``D = clamp(diag H, 1e-6, 1e32)``;
* inner loop: solve ``(H + lambda D) d = g`` (a failed Cholesky counts as a rejected step),
  ``l = L(0) - L(d)``; if ``l >= 0``: ``x' = x (+) d`` and ``c = f(x) - f(x')``; the step
  is taken when ``l > eps L(0)`` and the model fidelity ``c / l > 1e-3`` (then
  ``lambda /= 10`` and the iteration counts), the inner loop gives up without a step when
  ``|c| < rel_tol f(x)``, otherwise ``lambda *= 10`` and again, until ``lambda >= 1e5``;
* the outer loop stops after ``max_iterations`` steps, or when the decrease of f over the
  iteration is ``<= rel_tol`` relative or ``<= abs_tol`` absolute (an iteration without a
  step decreases nothing, so it ends the loop), or f is not finite.

``f`` is the problem's nonlinear cost (gtsam's ``graph.error``: half the whitened squared
residuals, robust losses as rho).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from scipy.linalg import lapack

EPS = float(np.finfo(float).eps)


class DenseProblem(Protocol):
    """What the loop needs of a problem (states are opaque to it)."""

    def error(self, state: Any) -> float:
        """Nonlinear cost f(state)."""

    def linearize(self, state: Any) -> tuple[np.ndarray, np.ndarray, float]:
        """(H = A'A [n,n], g = A'b [n], 0.5 b'b) of the whitened linearization at state."""

    def retract(self, state: Any, delta: np.ndarray) -> Any:
        """state (+) delta."""

    # optional: solve_damped(H, g, damping) -> d or None, a solver exploiting the problem's
    # structure (the module's solve_damped otherwise)


@dataclass(frozen=True)
class LMSettings:
    """gtsam.LevenbergMarquardtParams' defaults, diagonal damping on (viba.solve_lm)."""

    rel_tol: float = 1e-5
    abs_tol: float = 1e-9
    max_iterations: int = 100
    lambda_initial: float = 1e-5
    lambda_factor: float = 10.0
    lambda_upper: float = 1e5
    lambda_lower: float = 0.0
    min_model_fidelity: float = 1e-3
    min_diagonal: float = 1e-6
    max_diagonal: float = 1e32


@dataclass
class LMResult:
    state: Any
    error: float
    iterations: int  # accepted steps (gtsam's optimizer.iterations())
    linearizations: int
    evaluations: int  # cost evaluations of trial states


def solve_damped(H: np.ndarray, g: np.ndarray, damping: np.ndarray) -> np.ndarray | None:
    """(H + diag(damping)) d = g by Cholesky; None when it is not positive definite."""
    M = H.copy()
    M.reshape(-1)[:: M.shape[0] + 1] += damping
    _, d, info = lapack.dposv(M, g, lower=False, overwrite_a=True)  # Cholesky and solve
    if info != 0 or not math.isfinite(d.sum()):  # a sum is finite iff every entry is
        return None
    return d


def levenberg_marquardt(
    problem: DenseProblem,
    state: Any,
    settings: LMSettings,
    iteration_hook: Callable[[int, float, float], None] | None = None,
) -> LMResult:
    """Minimize problem.error from state; see the module doc for the rules.

    iteration_hook(iterations, cost before, cost after) is called after every outer
    iteration, as gtsam calls ``LevenbergMarquardtParams.iterationHook`` (iterations: the
    accepted steps so far); an exception it raises ends the solve and propagates."""
    solve = getattr(problem, "solve_damped", solve_damped)
    error = float(problem.error(state))
    lam = settings.lambda_initial
    iterations = linearizations = evaluations = 0
    if error <= 0.0 or iterations >= settings.max_iterations:
        return LMResult(state, error, iterations, linearizations, evaluations)
    new_error = error
    while True:
        current = new_error
        H, g, half_bb = problem.linearize(state)
        linearizations += 1
        diag = np.minimum(np.maximum(H.diagonal(), settings.min_diagonal), settings.max_diagonal)
        while True:  # the inner loop over lambda (gtsam's tryLambda)
            delta = solve(H, g, lam * diag)
            success = stop = False
            if delta is not None:
                lin_change = float(delta @ g - 0.5 * (delta @ (H @ delta)))
                if lin_change >= 0.0:
                    trial = problem.retract(state, delta)
                    trial_error = float(problem.error(trial))
                    evaluations += 1
                    change = error - trial_error
                    if lin_change > EPS * half_bb:
                        success = change / lin_change > settings.min_model_fidelity
                    stop = abs(change) < settings.rel_tol * error
            if success:
                state, error = trial, trial_error
                lam = max(settings.lambda_lower, lam / settings.lambda_factor)
                iterations += 1
                break
            if stop:
                break
            lam *= settings.lambda_factor
            if lam >= settings.lambda_upper:
                break
        new_error = error
        if iteration_hook is not None:
            iteration_hook(iterations, current, new_error)
        if iterations >= settings.max_iterations or not np.isfinite(current):
            break
        if _converged(settings, current, new_error):
            break
    return LMResult(state, error, iterations, linearizations, evaluations)


def _converged(settings: LMSettings, current: float, new: float) -> bool:
    """gtsam's checkConvergence (error threshold 0)."""
    if new <= 0.0:
        return True
    decrease = current - new
    return (settings.rel_tol > 0 and decrease / current <= settings.rel_tol) or (
        decrease <= settings.abs_tol
    )
