"""The feature-free VI-BA as one dense least-squares problem (for init/dense_lm.py).

The same residuals as the gtsam graph refine_ff builds (module doc there), evaluated in one
place: the inertial factors (ImuFactor, bias random walk, bias prior) by gtsam itself on
its Values (``graph.linearize`` -> dense ``hessian``), everything else in numpy: the
reprojection rows of all frames in one vectorized call (refine_ff.Reprojection), their
per-row robust weights, the gauge prior and the rows on the scales (ScaleRows).

Tangent layout of the dense vector (n = n² scales + 15 N):

    [ s~ (n²) | X(0) 6, V(0) 3, B(0) 6 | ... | X(N-1) 6, V(N-1) 3, B(N-1) 6 ]

Pose tangents are gtsam's ([omega, v] in the body frame), biases [b_a, b_g] as gtsam
orders a ConstantBias. The newest keyframe's state is last, which is what the covariance
stage wants (its marginal is the inverse of the last block of the Cholesky factor).

Costs are gtsam's: ``0.5 |r / sigma|^2`` per Gaussian row, ``rho(r / sigma)`` per robust
row (Scalar reweighting: rho of each row, Cauchy ``0.5 k^2 log(1 + e^2/k^2)``, Huber
``0.5 e^2`` / ``k (|e| - k/2)``) - checked against ``graph.error`` in the tests. The
linearization of a robust row is gtsam's too: Jacobian and residual whitened and scaled by
``sqrt(w(e))``, ``w = rho'(e) / e``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import gtsam
import numpy as np

from ffinit_core.init import viba
from ffinit_core.init.ff_rows import JacobianBuffer, ReprojectionRows, RowsAt

POSE, VEL, BIAS = 6, 3, 6
KF_DIM = POSE + VEL + BIAS


@dataclass
class FFState:
    """A point of the problem: gtsam Values of X(i), V(i), B(i), the keyframe rotations and
    positions read from them, and s~."""

    values: gtsam.Values
    R: np.ndarray  # [N,3,3] R_G_Ii
    p: np.ndarray  # [N,3] p_G_Ii
    s_tilde: np.ndarray  # [n²]
    cache: Any = None  # the problem's evaluation at this state (FFProblem._evaluate)


def poses_of(values: gtsam.Values, n_kf: int) -> tuple[np.ndarray, np.ndarray]:
    """R [N,3,3], p [N,3] of the Pose3 keys X(0..N-1), read in one call (key order)."""
    rows = gtsam.utilities.extractPose3(values)
    assert rows.shape[0] == n_kf, "the values hold other Pose3 keys than X(0..N-1)"
    return rows[:, :9].reshape(n_kf, 3, 3), np.ascontiguousarray(rows[:, 9:])


def robust_cost(e: np.ndarray, loss: str, k: float) -> tuple[float, Any]:
    """gtsam's per-row robust cost sum rho(e) and a function giving the weights
    w(e) = rho'(e) / e (computed only when a linearization needs them)."""
    if loss == "cauchy":
        q = e * e
        if k != 1.0:
            q *= 1.0 / (k * k)
        return 0.5 * k * k * float(np.log1p(q).sum()), lambda: 1.0 / (1.0 + q)
    if loss == "huber":
        a = np.abs(e)
        inside = a <= k
        rho = np.where(inside, 0.5 * e * e, k * (a - 0.5 * k))
        return float(rho.sum()), lambda: np.where(inside, 1.0, k / np.maximum(a, k))
    return 0.5 * float(np.vdot(e, e)), lambda: np.ones_like(e)


class ScaleRows:
    """Whitened residual rows on the scales alone (smoothness, scale prior, empty-region
    prior): r = (s[a] - s[b] or s[a] - c) / sigma, s = eps + softplus(s~).

    rows: which scale each row reads (a) and, for differences, subtracts (b, -1 = the
    constant c instead); sigmas per row. One object serves the gtsam CustomFactor (its
    unwhitened residual, see factor()) and the dense problem (whitened rows)."""

    def __init__(self, n_regions: int, a: np.ndarray, b: np.ndarray, c: np.ndarray, sigmas):
        self.n = int(n_regions)
        self.a = np.asarray(a, dtype=np.int64)
        self.b = np.asarray(b, dtype=np.int64)
        self.c = np.asarray(c, dtype=np.float64)
        self.sigmas = np.broadcast_to(np.asarray(sigmas, float), self.a.shape).copy()
        self._diff = self.b >= 0
        self._rows = np.arange(self.a.size)

    def __len__(self) -> int:
        return int(self.a.size)

    def evaluate(self, s_tilde: np.ndarray, jacobian: bool = False):
        """Unwhitened residual [R] and, on request, its Jacobian [R, n²] w.r.t. s~."""
        s, ds = viba.softplus_scale(s_tilde)
        bval = np.where(self._diff, s[np.maximum(self.b, 0)], self.c)
        r = s[self.a] - bval
        if not jacobian:
            return r, None
        J = np.zeros((self.a.size, self.n))
        J[self._rows, self.a] = ds[self.a]
        d = self._rows[self._diff]
        J[d, self.b[self._diff]] -= ds[self.b[self._diff]]
        return r, J

    def factor(self, isotropic: bool) -> gtsam.CustomFactor:
        """The rows as one gtsam CustomFactor on viba.S (Isotropic or Diagonal noise)."""

        def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
            r, J = self.evaluate(values.atVector(this.keys()[0]), H is not None)
            if H is not None:
                H[0] = J
            return r

        if isotropic:
            noise = gtsam.noiseModel.Isotropic.Sigma(len(self), float(self.sigmas[0]))
        else:
            noise = gtsam.noiseModel.Diagonal.Sigmas(self.sigmas)
        return gtsam.CustomFactor(noise, [viba.S], error)


class FFProblem:
    """The FF VI-BA in the dense layout of the module doc; see dense_lm.DenseProblem.

    inertial: the gtsam factors of viba.add_inertial except its gauge prior (a graph);
    rows: the reprojection rows (ff_rows.ReprojectionRows) with weights conf / sigma_px
    (gtsam's 1 / sigma); scale_rows: ScaleRows objects; gauge (R_p, p_p, sigma): the
    keyframe-0 prior of viba.gauge_prior_factor.
    """

    def __init__(
        self,
        inertial: gtsam.NonlinearFactorGraph,
        n_kf: int,
        rows: ReprojectionRows,
        robust_loss: str,
        robust_k: float,
        gauge: tuple[np.ndarray, np.ndarray, float],
        scale_rows: list[ScaleRows],
    ):
        self.inertial = inertial
        self.n_kf = int(n_kf)
        self.rows = rows
        ns = self.n_s = int(rows.n_regions)
        self.dim = ns + KF_DIM * self.n_kf
        self.loss, self.k = robust_loss, float(robust_k)
        self.R_p, self.p_p = np.asarray(gauge[0], float), np.asarray(gauge[1], float)
        self.R_pT = np.ascontiguousarray(self.R_p.T)
        self.gauge_w = 1.0 / float(gauge[2])
        # all rows on the scales as one matrix: whitened r = Dw s - cw
        self.scale_Dw, self.scale_cw = _stack_scale_rows(scale_rows, ns)
        self.keys, self.ordering, self._slices = _layout(ns, self.n_kf)
        # Linearization buffers and index maps (the maps shared by problems of the same
        # structure). Per frame, reduced columns [6 pose | 1 scratch | n² scales | b] (the
        # scratch holds the scale derivative, times a region one-hot it fills the scale
        # columns: a sample's derivative lands in its region's column) -> dense
        # columns [X(0) 6 | X(i) 6 | s~ n² | b] through Pmap = blockdiag(P_i, 0, I, 1). Rows
        # on X(0) and s~ alone (gauge prior, scale rows): one small Jacobian Jx [4 + R,
        # 6 + n² + 1]. The frame and Jx Grams are summed into the augmented [H g; g' b'b]
        # by one bincount over precomputed bins, gtsam's inertial part is added as a block.
        F, m = rows.shape
        W = 8 + ns
        self._buf = JacobianBuffer(F, m, W)  # A[f, column, pixel row, sample]
        A = self._buf.A
        self._A3 = A.reshape(F, W, 2 * m)
        self._A3T = self._A3.transpose(0, 2, 1)
        self._Ab = A[:, -1]
        Pmap, self._bins = _linear_maps(tuple(int(f) for f in rows.frames), ns, self.n_kf)
        self._Pmap = Pmap.copy()  # its P_i blocks are written by every linearization
        self._P6 = rows.constant_pose_maps(self._Pmap[:, :6, :12])
        self._PmapT = self._Pmap.transpose(0, 2, 1)
        # onehot[f, r, 0, k] = 1 where sample k of frame slot f lies in region r (the padding
        # repeats a real sample, its rows are 0 through the weight)
        self._onehot = (rows.region[:, None, None, :] == np.arange(ns)[None, :, None, None]) * 1.0
        self._A_scales = A[:, 7 : 7 + ns]
        Jx = self._Jx = np.zeros((4 + self.scale_Dw.shape[0], 7 + ns))
        Jx[4:, 6 : 6 + ns] = self.scale_Dw
        self._Jx_views = (Jx[0, :3], Jx[1:4, 3:6], Jx[1:4, -1], Jx[4:, 6:-1], Jx[4:, -1])
        self._JxT = Jx.T
        # the bincount's weights: the frame Grams, then the Jx Gram (written in place)
        E = Pmap.shape[2]
        self._weights = np.empty(F * E * E + Jx.shape[1] ** 2)
        self._w_frames = self._weights[: F * E * E].reshape(F, E, E)
        self._w_x = self._weights[F * E * E :].reshape(Jx.shape[1], Jx.shape[1])
        self._D1 = (self.dim + 1) ** 2

    # ------------------------------------------------------------------ states
    def initial_state(self, values: gtsam.Values, s_tilde: np.ndarray) -> FFState:
        R, p = poses_of(values, self.n_kf)
        return FFState(values, R, p, np.asarray(s_tilde, float).copy())

    def retract(self, state: FFState, delta: np.ndarray) -> FFState:
        vv = gtsam.VectorValues()
        for key, sl in zip(self.keys, self._slices, strict=True):
            vv.insert(key, delta[sl])
        values = state.values.retract(vv)
        R, p = poses_of(values, self.n_kf)
        return FFState(values, R, p, state.s_tilde + delta[: self.n_s])

    # ------------------------------------------------------------------ cost
    def _evaluate(self, state: FFState) -> _Eval:
        if state.cache is not None:
            return state.cache
        s = np.logaddexp(0.0, state.s_tilde)
        s += viba.SCALE_EPS  # as viba.softplus_scale
        at = self.rows.evaluate(state.R, state.p, s)
        rho, weight_of = robust_cost(at.ne, self.loss, self.k)
        # gauge prior (viba.gauge_prior_factor): [e_z . Log(R R_p^T), p - p_p] / sigma
        phi = gtsam.Rot3.Logmap(gtsam.Rot3(state.R[0] @ self.R_pT))
        dp = state.p[0] - self.p_p
        f_gauge = 0.5 * self.gauge_w**2 * (phi[2] * phi[2] + float(dp @ dp))
        r_s = self.scale_Dw @ s
        r_s -= self.scale_cw
        f = self.inertial.error(state.values) + f_gauge + rho + 0.5 * float(r_s @ r_s)
        state.cache = _Eval(at, weight_of, phi, dp, r_s, float(f))
        return state.cache

    def error(self, state: FFState) -> float:
        return self._evaluate(state).f

    def linearize(self, state: FFState) -> tuple[np.ndarray, np.ndarray, float]:
        ev = self._evaluate(state)
        if ev.linear is not None:
            return ev.linear
        D = self.dim
        ds = 0.5 * (1.0 + np.tanh(0.5 * state.s_tilde))  # as viba.softplus_scale
        # reprojection rows: robust-weighted reduced Jacobian and b, one Gram per frame
        sw = np.sqrt(ev.weight_of())
        A = self.rows.reduced_jacobian(ev.at, ds, self._buf, row_scale=sw)
        np.multiply(A[:, 6:7], self._onehot, out=self._A_scales)  # d r / d s~ in its column
        np.multiply(sw, ev.at.ne, out=self._Ab)  # b = -sqrt(w) c r
        self.rows.pose_maps(ev.at, out=self._P6)
        np.matmul(self._PmapT @ (self._A3 @ self._A3T), self._Pmap, out=self._w_frames)
        # gauge prior and scale rows
        w = self.gauge_w
        j_rot, j_pos, b_pos, j_s, b_s = self._Jx_views
        np.multiply(gtsam.Rot3.LogmapDerivative(ev.phi)[2] @ self.R_p, w, out=j_rot)
        np.multiply(state.R[0], w, out=j_pos)
        self._Jx[0, -1] = -w * ev.phi[2]
        np.multiply(ev.dp, -w, out=b_pos)
        np.multiply(self.scale_Dw, ds, out=j_s)
        np.negative(ev.r_s, out=b_s)
        np.matmul(self._JxT, self._Jx, out=self._w_x)
        aug = np.bincount(self._bins, self._weights, minlength=self._D1).reshape(D + 1, D + 1)
        # inertial factors: gtsam's own linearization [H g; g' b'b] in the same layout
        # (gtsam's ordering X(0), V(0), B(0), ...; its b is ours: ns + 15 N = D)
        lin = self.inertial.linearize(state.values)
        aug[self.n_s :, self.n_s :] += lin.augmentedHessian(self.ordering)
        ev.linear = (aug[:D, :D], aug[:D, D], 0.5 * float(aug[D, D]))
        return ev.linear

    def residual_norms(self, state: FFState) -> np.ndarray:
        """Reprojection error norm of every sample [M] (pixels, unweighted), in the rows'
        sorted order (rows.row_frame, rows.row_region give each one's keyframe and region)."""
        r = self.rows.sorted_residuals(self._evaluate(state).at)
        return np.linalg.norm(r, axis=1)


@dataclass
class _Eval:
    """One evaluation at a state, and what its linearization reuses."""

    at: RowsAt  # its ne: the whitened reprojection residuals, negated
    weight_of: Any  # () -> robust weights w(e) [F,2,m]
    phi: np.ndarray  # Log(R_G_I0 R_p^T) of the gauge prior
    dp: np.ndarray  # p_G_I0 - p_p
    r_s: np.ndarray  # whitened rows on the scales
    f: float
    linear: tuple | None = None  # (H, g, 0.5 b'b) once linearized


@lru_cache(maxsize=16)
def _layout(ns: int, n_kf: int) -> tuple[list[int], gtsam.Ordering, list[slice]]:
    """Keys X(0), V(0), B(0), X(1), ... (gtsam's ordering) and their dense slices."""
    keys = [k for i in range(n_kf) for k in (viba.X(i), viba.V(i), viba.B(i))]
    dims = [POSE, VEL, BIAS] * n_kf
    ends = ns + np.cumsum(dims)
    slices = [slice(int(e - d), int(e)) for e, d in zip(ends, dims, strict=True)]
    return keys, gtsam.Ordering(keys), slices


@lru_cache(maxsize=32)
def _linear_maps(frames: tuple[int, ...], ns: int, n_kf: int):
    """For one structure: Pmap [F, 8+ns, 13+ns] (its P_i block left zero) and the bins of
    FFProblem.linearize (frame Grams, then the Jx Gram) in the augmented [H g; g' b'b]
    (D+1)²."""
    F, W, E = len(frames), 8 + ns, 13 + ns
    D = ns + KF_DIM * n_kf
    Pmap = np.zeros((F, W, E))
    Pmap[:, 7 : 7 + ns, 12 : 12 + ns] = np.eye(ns)
    Pmap[:, W - 1, E - 1] = 1.0
    x0, s_cols = ns + np.arange(POSE), np.arange(ns)
    cols = [np.r_[x0, ns + KF_DIM * f + np.arange(POSE), s_cols, D] for f in frames]
    cols.append(np.r_[x0, s_cols, D])  # Jx
    bins = np.concatenate([(c[:, None] * (D + 1) + c[None, :]).reshape(-1) for c in cols])
    for a in (bins, Pmap):
        a.flags.writeable = False
    return Pmap, bins


def _stack_scale_rows(scale_rows: list[ScaleRows], n: int) -> tuple[np.ndarray, np.ndarray]:
    """Every ScaleRows as whitened rows of one matrix: r / sigma = Dw s - cw."""
    Ds, cs = [np.zeros((0, n))], [np.zeros(0)]
    for rows in scale_rows:
        Dm = np.zeros((len(rows), n))
        k = np.arange(len(rows))
        Dm[k, rows.a] = 1.0
        diff = rows.b >= 0
        Dm[k[diff], rows.b[diff]] = -1.0
        w = 1.0 / rows.sigmas
        Ds.append(Dm * w[:, None])
        cs.append(np.where(diff, 0.0, rows.c) * w)
    return np.concatenate(Ds), np.concatenate(cs)


@dataclass
class DenseInformation:
    """The information matrix of a solved FFProblem at its solution, on demand.

    It is what ``graph.linearize(values).hessian`` gives in the dense layout (newest
    keyframe state last; tests compare), for the covariance stage. It belongs to that graph
    and those values: the covariance uses it only while the refined solution still carries
    them (a caller who swaps the graph gets the graph's own linearization).
    """

    graph: Any
    values: Any
    problem: FFProblem
    state: FFState

    def hessian(self) -> np.ndarray:
        return self.problem.linearize(self.state)[0]
