"""Uniform cumulative cubic B-spline on SO(3) x R^3 for the IMU pose T_G_I(t).

The rotation uses the cumulative form on SO(3) (Kim et al. 1995; Sommer et al. 2020),

    R_G_I(t) = R_i * prod_{j=1..3} Exp(B~_j(u) d_j),   d_j = Log(R_{i+j-1}^T R_{i+j}),

and the position the same cumulative form in R^3 (an ordinary cubic B-spline). Keeping the
two apart ("split" SE(3) spline) gives the world acceleration p'' in closed form, so the
specific force a_m = R_I_G (p'' + g_G) and the body angular rate w = (R^T R')^v are exact
functions of time: the IMU synthesized from them integrates back to the spline.

Segment i (0 <= i <= n-4) spans [t0 + i dt, t0 + (i+1) dt] and uses control points i..i+3;
control point j sits near time t0 + (j-1) dt.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ffinit_core.errors import ConfigError

# Cumulative basis of the uniform cubic B-spline: B~(u) = C @ [1, u, u^2, u^3].
_C = (
    np.array(
        [[6.0, 0.0, 0.0, 0.0], [5.0, 3.0, -3.0, 1.0], [1.0, 3.0, 3.0, -2.0], [0.0, 0.0, 0.0, 1.0]]
    )
    / 6.0
)
# Ordinary (non-cumulative) basis, for least-squares fits of the position control points.
_M = (
    np.array(
        [[1.0, 4.0, 1.0, 0.0], [-3.0, 0.0, 3.0, 0.0], [3.0, -6.0, 3.0, 0.0], [-1.0, 3.0, -3.0, 1.0]]
    )
    / 6.0
)


def _hat(w: np.ndarray) -> np.ndarray:
    """Skew matrices [N,3,3] of vectors [N,3]."""
    z = np.zeros(w.shape[0])
    return np.stack(
        [
            np.stack([z, -w[:, 2], w[:, 1]], -1),
            np.stack([w[:, 2], z, -w[:, 0]], -1),
            np.stack([-w[:, 1], w[:, 0], z], -1),
        ],
        axis=1,
    )


@dataclass(frozen=True)
class SE3Spline:
    """Control poses (R_ctrl: Rotation of n, p_ctrl [n,3]) on a uniform knot grid.

    t0_s: start of segment 0 [s]; dt_s: knot spacing [s]. Valid times: [t0_s, t_end_s].
    """

    t0_s: float
    dt_s: float
    R_ctrl: Rotation
    p_ctrl: np.ndarray

    def __post_init__(self) -> None:
        if len(self.R_ctrl) != self.p_ctrl.shape[0] or self.p_ctrl.shape[0] < 4:
            raise ConfigError("spline.control_points", self.p_ctrl.shape, ">= 4 poses")
        if not self.dt_s > 0:
            raise ConfigError("spline.dt_s", self.dt_s, "> 0")

    @property
    def n(self) -> int:
        return int(self.p_ctrl.shape[0])

    @property
    def t_end_s(self) -> float:
        return self.t0_s + (self.n - 3) * self.dt_s

    def _segment(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
        x = (t - self.t0_s) / self.dt_s
        i = np.clip(np.floor(x).astype(np.int64), 0, self.n - 4)
        return i, x - i

    def _bases(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cumulative basis values and first / second time derivatives, each [N,4]."""
        z, o = np.zeros_like(u), np.ones_like(u)
        b0 = np.stack([o, u, u * u, u * u * u], -1) @ _C.T
        b1 = np.stack([z, o, 2 * u, 3 * u * u], -1) @ _C.T / self.dt_s
        b2 = np.stack([z, z, 2 * o, 6 * u], -1) @ _C.T / self.dt_s**2
        return b0, b1, b2

    def _rot_terms(self, i: np.ndarray, b0: np.ndarray) -> tuple[list[Rotation], list]:
        d, A = [], []
        for j in range(1, 4):
            rel = self.R_ctrl[i + j - 1].inv() * self.R_ctrl[i + j]
            d.append(rel.as_rotvec())
            A.append(Rotation.from_rotvec(b0[:, j : j + 1] * d[-1]))
        return A, d

    def rotation(self, t_s: np.ndarray) -> Rotation:
        """R_G_I at t_s [N]."""
        i, u = self._segment(t_s)
        b0, _, _ = self._bases(u)
        A, _ = self._rot_terms(i, b0)
        return self.R_ctrl[i] * A[0] * A[1] * A[2]

    def omega_body(self, t_s: np.ndarray) -> np.ndarray:
        """Body angular rate w_I [N,3] (rad/s): w = (R^T dR/dt)^v, closed form."""
        i, u = self._segment(t_s)
        b0, b1, _ = self._bases(u)
        A, d = self._rot_terms(i, b0)
        w = b1[:, 1:2] * d[0]
        for j in (1, 2):
            w = A[j].inv().apply(w) + b1[:, j + 1 : j + 2] * d[j]
        return w

    def _pos_terms(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
        i, u = self._segment(t_s)
        bases = self._bases(u)
        dp = [self.p_ctrl[i + j] - self.p_ctrl[i + j - 1] for j in range(1, 4)]
        return i, bases, dp

    def position(self, t_s: np.ndarray, order: int = 0) -> np.ndarray:
        """p_G_I [N,3] (order 0), velocity v_G_I (1) or acceleration a_G (2)."""
        i, bases, dp = self._pos_terms(t_s)
        b = bases[order]
        out = sum(b[:, j : j + 1] * dp[j - 1] for j in range(1, 4))
        return out + (self.p_ctrl[i] if order == 0 else 0.0)

    def velocity(self, t_s: np.ndarray) -> np.ndarray:
        return self.position(t_s, 1)

    def acceleration(self, t_s: np.ndarray) -> np.ndarray:
        return self.position(t_s, 2)


def knot_grid(t_start_s: float, t_end_s: float, dt_s: float) -> tuple[float, int]:
    """(t0, n) of a knot grid whose valid range covers [t_start, t_end]."""
    n_seg = int(np.ceil((t_end_s - t_start_s) / dt_s - 1e-9))
    return t_start_s, max(n_seg, 1) + 3


def fit_spline(
    t_s: np.ndarray, R_G_I: Rotation, p_G_I: np.ndarray, dt_s: float, smooth: float = 1e-5
) -> SE3Spline:
    """Fit control poses to sampled poses (t_s [M] increasing, R_G_I of M, p_G_I [M,3]).

    Position: linear least squares on the B-spline basis plus a small second-difference
    penalty (smooth, relative to the data weight) so knots without samples stay defined.
    Rotation: Gauss-Newton on r_m = Log(R(t_m)^T R_gt(t_m)) with the basis weights as
    Jacobian (exact to first order for the small relative rotations of a dense trajectory),
    starting from the slerped samples at the knot times.
    """
    from scipy.linalg import cho_solve_banded, cholesky_banded
    from scipy.spatial.transform import Slerp

    t_s = np.asarray(t_s, dtype=np.float64)
    t0, n = knot_grid(float(t_s[0]), float(t_s[-1]), dt_s)
    ident = Rotation.from_quat(np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)))
    i, u = SE3Spline(t0, dt_s, ident, np.zeros((n, 3)))._segment(t_s)
    Bm = np.stack([np.ones_like(u), u, u * u, u**3], -1) @ _M  # weights of ctrl i..i+3
    # Normal equations in banded (lower) form: band[k, j] = N[j + k, j], bandwidth 3.
    band = np.zeros((4, n))
    for a in range(4):
        for b in range(a + 1):
            np.add.at(band[a - b], i + b, Bm[:, a] * Bm[:, b])
    w_smooth = smooth * float(np.mean(band[0]))
    d2 = np.array([1.0, -2.0, 1.0])  # rows of the second-difference operator
    rows = np.arange(n - 2)
    for a in range(3):
        for b in range(a + 1):
            np.add.at(band[a - b], rows + b, w_smooth * d2[a] * d2[b])
    band[0] += 1e-9
    chol = cholesky_banded(band, lower=True)  # factored once, reused by every GN step

    def solve(y: np.ndarray) -> np.ndarray:
        rhs = np.zeros((n, y.shape[1]))
        for a in range(4):
            np.add.at(rhs, i + a, Bm[:, a : a + 1] * y)
        return cho_solve_banded((chol, True), rhs)

    p_ctrl = solve(np.asarray(p_G_I, dtype=np.float64))
    tau = np.clip(t0 + (np.arange(n) - 1.0) * dt_s, t_s[0], t_s[-1])
    R_ctrl = Slerp(t_s, R_G_I)(tau)
    for _ in range(20):
        spl = SE3Spline(t0, dt_s, R_ctrl, p_ctrl)
        delta = solve((spl.rotation(t_s).inv() * R_G_I).as_rotvec())
        R_ctrl = R_ctrl * Rotation.from_rotvec(delta)
        if np.max(np.linalg.norm(delta, axis=1)) < 1e-10:
            break
    return SE3Spline(t0, dt_s, R_ctrl, p_ctrl)
