"""gtsam's fixed-lag smoother, with QR elimination where its Cholesky misreads the system.

gtsam's Cholesky elimination (``choleskyPartial``) declares a clique indeterminant when two
consecutive pivots of its frontal block differ by 2^12 or more (``underconstrained
ExponentDifference``), a test meant to catch rank deficiency. The VIO graph trips it while
positive definite: the bias random walk between keyframes 0.1 s apart is very tight (b_g
σ = 7.0e-6 rad/s on the TUM-VI twins) and an inflated start prior on b_g is loose; with the
prior's σ_bg ≥ 4096 × 7.0e-6 = 0.029 rad/s gtsam throws "Indeterminant linear system" at the
first keyframe (measured: 0.027 passes, 0.029 throws; LAPACK's Cholesky factors the same
Hessian, condition 9e10; docs/tracking.md). OpenVINS's ×10 on b_g's variance takes a typical
initializer σ_bg of 0.01 rad/s past that. QR elimination (on the Jacobian) has no such test.

Policy: Cholesky (the faster one); when it throws, the smoother is rebuilt with QR from the
failed one's factors, timestamps and the last estimate, and the update is redone; after one
lag of QR it is rebuilt with Cholesky again (QR again if that throws). A truly rank-deficient
graph does not throw under QR: its estimate runs off and the tracker's state bounds call it
track.diverged. ``fallbacks`` counts the switches to QR.
"""

from __future__ import annotations

import gtsam

CHOLESKY, QR = "CHOLESKY", "QR"


def is_indeterminant(exc: Exception) -> bool:
    """gtsam's IndeterminantLinearSystemException (its message; the binding's type is
    RuntimeError). The spelling changed between versions ("Indeterminant", "Indeterminate")."""
    return "ndetermin" in str(exc)


class FixedLagSolver:
    """An ``IncrementalFixedLagSmoother`` (lag_s, relinearization threshold, one
    relinearization check per update, reused factor slots) that falls back to QR (unless
    fallback is False: gtsam's exception then propagates, as before the fallback)."""

    def __init__(self, lag_s: float, relinearize_threshold: float, fallback: bool = True):
        self.lag_s = float(lag_s)
        self.fallback = bool(fallback)
        self.relinearize_threshold = float(relinearize_threshold)
        self.factorization = CHOLESKY
        self.smoother = self._new(CHOLESKY)
        self.estimate = gtsam.Values()  # the latest estimate of every key in the window
        self.fallbacks = 0
        self._qr_until = float("inf")  # time [s] after which QR goes back to Cholesky

    def _new(self, factorization: str) -> gtsam.IncrementalFixedLagSmoother:
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(self.relinearize_threshold)
        params.relinearizeSkip = 1
        params.findUnusedFactorSlots = True  # marginalized slots are reused: bounded memory
        params.setFactorization(factorization)
        return gtsam.IncrementalFixedLagSmoother(self.lag_s, params)

    def update(
        self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, stamps: dict[int, float],
        extra_iterations: int = 0,
    ) -> None:  # fmt: skip
        """Add factors, values and key timestamps [s], marginalize what left the lag, iterate
        extra_iterations more times and read the estimate. Raises gtsam's RuntimeError only
        when QR fails too (or for an error that is not an indeterminant system)."""
        try:
            self._iterate(graph, values, stamps, extra_iterations)
        except RuntimeError as exc:
            if self.factorization == QR or not self.fallback or not is_indeterminant(exc):
                raise
            self._rebuild(QR, self._carried(self.smoother), self._stamps(stamps))
            self.fallbacks += 1
            self._qr_until = max(stamps.values(), default=0.0) + self.lag_s
            for _ in range(extra_iterations):
                self.smoother.update()
            self.estimate = self.smoother.calculateEstimate()
            return
        t = max(stamps.values(), default=0.0)
        if self.factorization == QR and t > self._qr_until:
            try:
                self._rebuild(CHOLESKY, self._carried(self.smoother), self.smoother.timestamps())
                self.estimate = self.smoother.calculateEstimate()
            except RuntimeError as exc:
                if not is_indeterminant(exc):
                    raise
                self._rebuild(QR, self._carried(self.smoother), self.smoother.timestamps())
                self._qr_until = t + self.lag_s

    def _iterate(self, graph, values, stamps, extra_iterations: int) -> None:
        self.smoother.update(graph, values, stamps)
        for _ in range(extra_iterations):
            self.smoother.update()
        self.estimate = self.smoother.calculateEstimate()

    def _stamps(self, new: dict[int, float]) -> dict[int, float]:
        return {**self.smoother.timestamps(), **new}

    def _carried(self, smoother) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
        """The factors of a smoother (its marginal factors included, empty slots skipped) and
        values for every key: the last estimate, the linearization point for keys newer."""
        factors = smoother.getFactors()
        graph = gtsam.NonlinearFactorGraph()
        for i in range(factors.size()):
            if factors.exists(i):
                graph.add(factors.at(i))
        values = gtsam.Values(smoother.getLinearizationPoint())
        values.update(self.estimate)  # its keys are a subset (marginalized from both)
        return graph, values

    def _rebuild(self, factorization: str, carried, stamps: dict[int, float]) -> None:
        graph, values = carried
        keep = set(values.keys())
        smoother = self._new(factorization)
        smoother.update(graph, values, {k: t for k, t in stamps.items() if k in keep})
        self.smoother, self.factorization = smoother, factorization
