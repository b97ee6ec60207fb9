"""The feature VI-BA (baselines/feature_ba.py) as one dense least-squares problem for
init/dense_lm.py: the same residuals as its gtsam graph, gtsam's LM step for step.

The inertial factors (ImuFactor, bias random walk, bias prior) are gtsam's own, linearized
on its Values as in init/ff_problem.py; the projection and depth rows are the compiled
kernels of baselines/feature_kernel.py; the gauge prior on keyframe 0 is
ff_problem.GaugePrior's arithmetic. Dense layout (n = 15 N + P + 3 T):

    [ X(0) 6, V(0) 3, B(0) 6 | ... | X(N-1), V(N-1), B(N-1) | depth parameters P | L(t) 3 ... ]

(gtsam's ordering of the inertial keys first; each keyframe with depth factors has k = 1 or
2 parameters [log a_i (, b_i)]; the T landmarks last). The damped solve eliminates the
landmarks first (their blocks are 3x3: a Schur complement of size 15 N + P, then LAPACK's
Cholesky), which is gtsam's answer to rounding: a step its elimination finds indefinite is
rejected here too. ``information()`` reorders the Hessian with the newest keyframe's state
last, as the covariance stage wants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np
from scipy.linalg import lapack

from ffinit_core.baselines import feature_kernel as kern
from ffinit_core.init import ff_kernel, viba
from ffinit_core.init.ff_problem import poses_of

KF_DIM = 15


@dataclass
class FeatureState:
    """Values of X, V, B (gtsam), the keyframe rotations and positions read from them, the
    landmarks [T, 3] (G) and the depth parameters [N, 2] (unused entries 0)."""

    values: gtsam.Values
    R: np.ndarray
    p: np.ndarray
    L: np.ndarray
    prm: np.ndarray
    cache: Any = None


@dataclass
class _Eval:
    phi: np.ndarray
    dp: np.ndarray
    f: float
    linear: tuple | None = None


class FeatureProblem:
    """The feature VI-BA of one round of feature_ba.refine_features; see dense_lm.

    inertial: add_inertial's factors without the gauge prior (a graph); gauge (R_p, p_p,
    sigma); tracks [T]: the track index of every landmark (rows of uv); obs_t, obs_i: the
    landmark (0..T-1) and keyframe of every observation, uv [O, 2] normalized, sigma [O]
    (sigma_px / pixel scale); depth: (obs_t, obs_i, d, shift, sigma) of the depth rows and
    has_prm [N] (keyframes with depth parameters), or None.
    """

    def __init__(self, inertial, n_kf, gauge, obs_t, obs_i, uv, sigma, calib, loss, k,
                 n_landmarks, depth=None):  # fmt: skip
        self.inertial = inertial
        self.n_kf = int(n_kf)
        self.T = int(n_landmarks)
        self.R_p, self.p_p = np.asarray(gauge[0], float), np.asarray(gauge[1], float)
        self.R_pT = np.ascontiguousarray(self.R_p.T)
        self.gauge_w = 1.0 / float(gauge[2])
        i64, f64 = np.int64, np.float64
        self.obs = (np.ascontiguousarray(obs_t, i64), np.ascontiguousarray(obs_i, i64),
                    np.ascontiguousarray(uv, f64),
                    np.ascontiguousarray(1.0 / np.asarray(sigma, f64)))  # fmt: skip
        self.R_I_C = np.ascontiguousarray(calib.R_I_C, f64)
        self.p_I_C = np.ascontiguousarray(calib.p_I_C, f64)
        self.ez = np.ascontiguousarray(self.R_I_C[:, 2])
        self.loss, self.k = ff_kernel.LOSS_CODES.get(loss, ff_kernel.LOSS_NONE), float(k)
        self.col_pose = (KF_DIM * np.arange(self.n_kf)).astype(i64)
        self.col_prm = np.zeros(self.n_kf, i64)
        self.depth, n_prm = None, 0
        if depth is not None:
            d_t, d_i, d, shift, d_sigma, has_prm = depth
            kp = 2 if shift else 1
            has_prm = np.asarray(has_prm, bool)
            self.col_prm[has_prm] = KF_DIM * self.n_kf + kp * np.arange(int(has_prm.sum()))
            self.prm_keys = np.flatnonzero(has_prm)
            self.kp = kp
            n_prm = kp * int(has_prm.sum())
            self.depth = (np.ascontiguousarray(d_t, i64), np.ascontiguousarray(d_i, i64),
                          np.ascontiguousarray(d, f64), bool(shift),
                          1.0 / float(d_sigma))  # fmt: skip
        self.n_x = KF_DIM * self.n_kf + n_prm
        self.dim = self.n_x + 3 * self.T
        self.col_L = (self.n_x + 3 * np.arange(self.T)).astype(i64)
        self.keys = [key for i in range(self.n_kf) for key in (viba.X(i), viba.V(i), viba.B(i))]
        self.ordering = gtsam.Ordering(self.keys)
        dims = [6, 3, 6] * self.n_kf
        ends = np.cumsum(dims)
        self._slices = [slice(int(e - d), int(e)) for e, d in zip(ends, dims, strict=True)]
        self._rows = self._coupling()
        self._gauge_cols = np.r_[np.arange(6), self.dim].astype(i64)  # X(0), b
        self._Cinv = np.empty((self.T, 3, 3))
        self._S = np.empty((self.n_x, self.n_x))
        self._s = np.empty(self.n_x)

    def _coupling(self) -> tuple[np.ndarray, np.ndarray]:
        """Per landmark the columns < n_x its rows touch (its keyframes' poses and depth
        parameters), ascending, CSR: the nonzero rows of its block of H."""
        obs_t, obs_i = self.obs[0], self.obs[1]
        t = [np.repeat(obs_t, 6)]
        c = [(self.col_pose[obs_i][:, None] + np.arange(6)).ravel()]
        if self.depth is not None:
            d_t, d_i = self.depth[0], self.depth[1]
            t.append(np.repeat(d_t, self.kp))
            c.append((self.col_prm[d_i][:, None] + np.arange(self.kp)).ravel())
        pairs = np.unique(np.concatenate(t) * self.n_x + np.concatenate(c))  # sorted
        ptr = np.zeros(self.T + 1, np.int64)
        ptr[1:] = np.cumsum(np.bincount(pairs // self.n_x, minlength=self.T))
        return ptr, (pairs % self.n_x).astype(np.int64)

    # ------------------------------------------------------------------ states
    def initial_state(self, values: gtsam.Values, L: np.ndarray, prm: np.ndarray) -> FeatureState:
        R, p = poses_of(values, self.n_kf)
        return FeatureState(values, R, p, np.array(L, float), np.array(prm, float))

    def retract(self, state: FeatureState, delta: np.ndarray) -> FeatureState:
        vv = gtsam.VectorValues()
        for key, sl in zip(self.keys, self._slices, strict=True):
            vv.insert(key, delta[sl])
        values = state.values.retract(vv)
        R, p = poses_of(values, self.n_kf)
        L = state.L + delta[self.n_x :].reshape(self.T, 3)
        prm = state.prm.copy()
        if self.depth is not None:
            base = KF_DIM * self.n_kf
            prm[self.prm_keys, : self.kp] += delta[base : self.n_x].reshape(-1, self.kp)
        return FeatureState(values, R, p, L, prm)

    # ------------------------------------------------------------------ cost
    def _evaluate(self, st: FeatureState) -> _Eval:
        if st.cache is not None:
            return st.cache
        f = kern.projection_cost(st.R, st.p, st.L, *self.obs, self.R_I_C, self.p_I_C,
                                 self.loss, self.k)  # fmt: skip
        if self.depth is not None:
            d_t, d_i, d, shift, inv_s = self.depth
            f += kern.depth_cost(st.R, st.p, st.L, st.prm, d_t, d_i, d, shift, self.ez,
                                 self.p_I_C, inv_s, self.loss, self.k)  # fmt: skip
        phi = gtsam.Rot3.Logmap(gtsam.Rot3(st.R[0] @ self.R_pT))
        dp = st.p[0] - self.p_p
        f += 0.5 * self.gauge_w**2 * (phi[2] * phi[2] + float(dp @ dp))
        f += self.inertial.error(st.values)
        st.cache = _Eval(phi, dp, float(f))
        return st.cache

    def error(self, st: FeatureState) -> float:
        return self._evaluate(st).f

    def linearize(self, st: FeatureState) -> tuple[np.ndarray, np.ndarray, float]:
        ev = self._evaluate(st)
        if ev.linear is not None:
            return ev.linear
        D = self.dim
        aug = np.zeros((D + 1, D + 1))
        kern.projection_normal(st.R, st.p, st.L, *self.obs, self.R_I_C, self.p_I_C, self.loss,
                               self.k, self.col_pose, self.col_L, aug)  # fmt: skip
        if self.depth is not None:
            d_t, d_i, d, shift, inv_s = self.depth
            kern.depth_normal(st.R, st.p, st.L, st.prm, d_t, d_i, d, shift, self.ez,
                              self.p_I_C, inv_s, self.loss, self.k, self.col_pose,
                              self.col_prm, self.col_L, aug)  # fmt: skip
        # gauge prior (viba.gauge_prior_factor): rows [e_z . Log(R R_p'), p - p_p] / sigma
        w = self.gauge_w
        Jg = np.zeros((4, 7))
        Jg[0, :3] = (gtsam.Rot3.LogmapDerivative(ev.phi) @ self.R_p)[2] * w
        Jg[1:, 3:6] = st.R[0] * w
        Jg[0, 6] = -w * ev.phi[2]
        Jg[1:, 6] = -w * ev.dp
        ff_kernel.add_gram(aug, Jg, self._gauge_cols)
        lin = self.inertial.linearize(st.values)
        n = KF_DIM * self.n_kf
        block = lin.augmentedHessian(self.ordering)  # [n + 1]²: its last row / column is b
        aug[:n, :n] += block[:n, :n]
        aug[:n, D] += block[:n, n]
        aug[D, :n] += block[n, :n]
        aug[D, D] += block[n, n]
        ev.linear = (aug[:D, :D], aug[:D, D], 0.5 * float(aug[D, D]))
        return ev.linear

    def solve_damped(self, H: np.ndarray, g: np.ndarray, damping: np.ndarray) -> np.ndarray | None:
        """(H + diag(damping)) d = g with the landmarks eliminated; None when not positive
        definite (a rejected step, as gtsam's indeterminant system)."""
        ptr, rows = self._rows
        if not kern.schur_reduce(H, g, damping, self.n_x, ptr, rows, self._Cinv, self._S,
                                 self._s):  # fmt: skip
            return None
        _, dx, info = lapack.dposv(self._S, self._s, lower=False, overwrite_a=True,
                                   overwrite_b=True)  # fmt: skip
        if info != 0 or not math.isfinite(dx.sum()):
            return None
        out = np.empty(self.dim)
        kern.schur_back(H, g, self.n_x, ptr, rows, self._Cinv, dx, out)
        return out if math.isfinite(out.sum()) else None

    def information(self, st: FeatureState) -> np.ndarray:
        """The Hessian at st with the newest keyframe's X, V, B last (covariance stage)."""
        H = self.linearize(st)[0]
        new = np.arange(KF_DIM * (self.n_kf - 1), KF_DIM * self.n_kf)
        order = np.r_[np.setdiff1d(np.arange(self.dim), new), new]
        return H[np.ix_(order, order)]

    def observation_errors(self, st: FeatureState) -> np.ndarray:
        """|reprojection - observation| [O] (normalized units; inf behind the camera)."""
        q = (st.L[self.obs[0]] - st.p[self.obs[1]])[:, None, :] @ st.R[self.obs[1]]
        pc = (q[:, 0] - self.p_I_C) @ self.R_I_C
        with np.errstate(divide="ignore", invalid="ignore"):
            e = np.linalg.norm(pc[:, :2] / pc[:, 2:] - self.obs[2], axis=1)
        return np.where(pc[:, 2] > 0, e, np.inf)


@dataclass
class FeatureInformation:
    """The information matrix of a solved FeatureProblem at its solution (covariance stage;
    see ff_problem.DenseInformation: only while the result carries its graph and values)."""

    graph: Any
    values: Any
    problem: FeatureProblem
    state: FeatureState

    def hessian(self) -> np.ndarray:
        return self.problem.information(self.state)
