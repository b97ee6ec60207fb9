"""The feature VI-BA's rows in compiled loops (baselines/feature_problem.py): projections,
depth factors, and the damped solve with the landmarks eliminated.

Projection row pair of observation (t, i), as gtsam's ``GenericProjectionFactorCal3_S2``
with K = identity and body_P_sensor = (R_I_C, p_I_C): the landmark L_t (G) in the body
frame q = R_iᵀ (L_t - p_i), in the camera p_C = R_I_Cᵀ (q - p_I_C), the residual
e = (π(p_C) - uv) / σ (π(p) = [x/z, y/z]). With D = d π / d p_C and M = D R_I_Cᵀ [2,3]:
d e / d[ω, v]_i = [M [q]x | -M] / σ (the body tangent of gtsam's Pose3), d e / d L_t =
M R_iᵀ / σ. A point at or behind the camera (z <= 0) gives gtsam's cheirality answer: the
unwhitened residual [2, 2] (2 f, f = 1) and zero Jacobians.

Depth row of observation (t, i) with the model's depth d (feature_ba._depth_factor):
r = (log z - log(a d + b)) / σ_d with z = ez · (q - p_I_C) (ez: the camera's optical axis in
the body frame), a = exp(prm_i[0]), b = prm_i[1] (or 0); 0 with zero Jacobians unless
z > 1e-6 and a d + b > 1e-6. d r / d[ω, v] = [gz [q]x | -gz] / σ_d (gz = ez / z),
d r / d prm = [-a d / m, -1 / m] / σ_d, d r / d L = gz R_iᵀ / σ_d.

Every row carries the per-row robust loss of ff_kernel (LOSS_*): cost rho(e), and in the
normal equations the row scaled by sqrt(w(e)). Columns of the augmented matrix aug
[D+1, D+1]: keyframe i's pose at col_pose[i] (+6), its depth parameters at col_prm[i],
track t's landmark at col_L[t] (+3), b at D.
"""

from __future__ import annotations

import math

import numpy as np

from ffinit_core.init.ff_kernel import _rho_and_weight, _weight
from ffinit_core.jit import njit, warm_up

#: the unwhitened residual gtsam's projection factor returns for a point behind the camera
CHEIRALITY_RESIDUAL = 2.0


@njit
def _body_point(R, p, L, i, t, q):
    """q = R_iᵀ (L_t - p_i) (written into q [3])."""
    d0, d1, d2 = L[t, 0] - p[i, 0], L[t, 1] - p[i, 1], L[t, 2] - p[i, 2]
    for a in range(3):
        q[a] = R[i, 0, a] * d0 + R[i, 1, a] * d1 + R[i, 2, a] * d2


@njit
def _projection(R_I_C, p_I_C, q, uv0, uv1, pc):
    """(residual x, residual y, z) of one observation, pc [3] the point in the camera."""
    e0, e1, e2 = q[0] - p_I_C[0], q[1] - p_I_C[1], q[2] - p_I_C[2]
    for a in range(3):  # R_I_Cᵀ (q - p_I_C)
        pc[a] = R_I_C[0, a] * e0 + R_I_C[1, a] * e1 + R_I_C[2, a] * e2
    z = pc[2]
    if not z > 0.0:
        return CHEIRALITY_RESIDUAL, CHEIRALITY_RESIDUAL, z
    return pc[0] / z - uv0, pc[1] / z - uv1, z


@njit
def projection_cost(R, p, L, obs_t, obs_i, uv, inv_sigma, R_I_C, p_I_C, loss, k):
    """Sum of rho over the projection rows."""
    q, pc = np.empty(3), np.empty(3)
    inv_k2 = 1.0 / (k * k)
    total = 0.0
    for o in range(obs_t.shape[0]):
        _body_point(R, p, L, obs_i[o], obs_t[o], q)
        r0, r1, _ = _projection(R_I_C, p_I_C, q, uv[o, 0], uv[o, 1], pc)
        total += _rho_and_weight(r0 * inv_sigma[o], loss, k, inv_k2)[0]
        total += _rho_and_weight(r1 * inv_sigma[o], loss, k, inv_k2)[0]
    return total


@njit
def _add_rows(aug, cols, J, n, D):
    """aug[cols, cols] += J'J and aug[cols, D] += J'b for two rows J [2, > n] whose first n
    columns are the Jacobian and column n is b."""
    for a in range(n):
        ca = cols[a]
        for c in range(n):
            aug[ca, cols[c]] += J[0, a] * J[0, c] + J[1, a] * J[1, c]
        v = J[0, a] * J[0, n] + J[1, a] * J[1, n]
        aug[ca, D] += v
        aug[D, ca] += v
    aug[D, D] += J[0, n] * J[0, n] + J[1, n] * J[1, n]


@njit
def projection_normal(R, p, L, obs_t, obs_i, uv, inv_sigma, R_I_C, p_I_C, loss, k, col_pose,
                      col_L, aug):  # fmt: skip
    """Add the robust-weighted normal equations of the projection rows to aug."""
    D = aug.shape[0] - 1
    q, pc = np.empty(3), np.empty(3)
    J = np.empty((2, 10))  # [pose 6 | landmark 3 | b]
    cols = np.empty(9, np.int64)
    inv_k2 = 1.0 / (k * k)
    for o in range(obs_t.shape[0]):
        i, t = obs_i[o], obs_t[o]
        _body_point(R, p, L, i, t, q)
        r0, r1, z = _projection(R_I_C, p_I_C, q, uv[o, 0], uv[o, 1], pc)
        s = inv_sigma[o]
        e0, e1 = r0 * s, r1 * s
        sw0 = math.sqrt(_weight(e0, loss, k, inv_k2))
        sw1 = math.sqrt(_weight(e1, loss, k, inv_k2))
        J[:] = 0.0
        J[0, 9], J[1, 9] = -sw0 * e0, -sw1 * e1
        if z > 0.0:
            iz = 1.0 / z
            x, y = pc[0] * iz, pc[1] * iz
            for a in range(3):  # M = D R_I_Cᵀ, D = [[1, 0, -x], [0, 1, -y]] / z
                m0 = (R_I_C[a, 0] - x * R_I_C[a, 2]) * iz * s * sw0
                m1 = (R_I_C[a, 1] - y * R_I_C[a, 2]) * iz * s * sw1
                J[0, 3 + a], J[1, 3 + a] = -m0, -m1  # d / d v = -M
                # d / d ω = M [q]x: row a of [q]x is [0, -q2, q1], [q2, 0, -q0], [-q1, q0, 0]
                if a == 0:
                    J[0, 1] -= m0 * q[2]
                    J[0, 2] += m0 * q[1]
                    J[1, 1] -= m1 * q[2]
                    J[1, 2] += m1 * q[1]
                elif a == 1:
                    J[0, 0] += m0 * q[2]
                    J[0, 2] -= m0 * q[0]
                    J[1, 0] += m1 * q[2]
                    J[1, 2] -= m1 * q[0]
                else:
                    J[0, 0] -= m0 * q[1]
                    J[0, 1] += m0 * q[0]
                    J[1, 0] -= m1 * q[1]
                    J[1, 1] += m1 * q[0]
                for c in range(3):  # d / d L = M R_iᵀ
                    J[0, 6 + c] += m0 * R[i, c, a]
                    J[1, 6 + c] += m1 * R[i, c, a]
        for a in range(6):
            cols[a] = col_pose[i] + a
        for a in range(3):
            cols[6 + a] = col_L[t] + a
        _add_rows(aug, cols, J, 9, D)


@njit
def _depth_row(R, p, L, prm, i, t, d, shift, ez, p_I_C, q):
    """(r unwhitened, z, model a d + b, good) of one depth observation; q [3] the body point."""
    _body_point(R, p, L, i, t, q)
    z = ez[0] * (q[0] - p_I_C[0]) + ez[1] * (q[1] - p_I_C[1]) + ez[2] * (q[2] - p_I_C[2])
    a = math.exp(prm[i, 0])
    b = prm[i, 1] if shift else 0.0
    model = a * d + b
    good = z > 1e-6 and model > 1e-6
    r = math.log(z) - math.log(model) if good else 0.0
    return r, z, model, good


@njit
def depth_cost(R, p, L, prm, obs_t, obs_i, depth, shift, ez, p_I_C, inv_sigma, loss, k):
    """Sum of rho over the depth rows."""
    q = np.empty(3)
    inv_k2 = 1.0 / (k * k)
    total = 0.0
    for o in range(obs_t.shape[0]):
        r = _depth_row(R, p, L, prm, obs_i[o], obs_t[o], depth[o], shift, ez, p_I_C, q)[0]
        total += _rho_and_weight(r * inv_sigma, loss, k, inv_k2)[0]
    return total


@njit
def depth_normal(R, p, L, prm, obs_t, obs_i, depth, shift, ez, p_I_C, inv_sigma, loss, k,
                 col_pose, col_prm, col_L, aug):  # fmt: skip
    """Add the robust-weighted normal equations of the depth rows to aug (one row each:
    pose 6, parameters 1 or 2, landmark 3)."""
    D = aug.shape[0] - 1
    q = np.empty(3)
    n_prm = 2 if shift else 1
    n = 9 + n_prm
    J = np.zeros((2, 12))  # row 0 the depth row, row 1 unused (zero)
    cols = np.empty(11, np.int64)
    inv_k2 = 1.0 / (k * k)
    for o in range(obs_t.shape[0]):
        i, t = obs_i[o], obs_t[o]
        r, z, model, good = _depth_row(R, p, L, prm, i, t, depth[o], shift, ez, p_I_C, q)
        e = r * inv_sigma
        sw = math.sqrt(_weight(e, loss, k, inv_k2))
        J[0, :] = 0.0
        if good:
            f = inv_sigma * sw / z
            g0, g1, g2 = ez[0] * f, ez[1] * f, ez[2] * f  # gz, whitened and weighted
            J[0, 0] = g1 * q[2] - g2 * q[1]  # gz [q]x
            J[0, 1] = g2 * q[0] - g0 * q[2]
            J[0, 2] = g0 * q[1] - g1 * q[0]
            J[0, 3], J[0, 4], J[0, 5] = -g0, -g1, -g2
            a = math.exp(prm[i, 0])
            J[0, 6] = -(a * depth[o]) / model * inv_sigma * sw
            if shift:
                J[0, 7] = -1.0 / model * inv_sigma * sw
            for c in range(3):  # gz R_iᵀ
                J[0, 6 + n_prm + c] = g0 * R[i, c, 0] + g1 * R[i, c, 1] + g2 * R[i, c, 2]
        J[0, n] = -sw * e
        for a in range(6):
            cols[a] = col_pose[i] + a
        for a in range(n_prm):
            cols[6 + a] = col_prm[i] + a
        for a in range(3):
            cols[6 + n_prm + a] = col_L[t] + a
        _add_rows(aug, cols, J, n, D)


@njit
def _chol3_inverse(C, out):
    """out = C⁻¹ of a symmetric 3x3 C by Cholesky; False when C is not positive definite."""
    l00 = C[0, 0]
    if not l00 > 0.0:
        return False
    l00 = math.sqrt(l00)
    l10, l20 = C[1, 0] / l00, C[2, 0] / l00
    l11 = C[1, 1] - l10 * l10
    if not l11 > 0.0:
        return False
    l11 = math.sqrt(l11)
    l21 = (C[2, 1] - l20 * l10) / l11
    l22 = C[2, 2] - l20 * l20 - l21 * l21
    if not l22 > 0.0:
        return False
    l22 = math.sqrt(l22)
    # L⁻¹ (lower), then C⁻¹ = L⁻ᵀ L⁻¹
    i00, i11, i22 = 1.0 / l00, 1.0 / l11, 1.0 / l22
    i10 = -l10 * i00 * i11
    i21 = -l21 * i11 * i22
    i20 = -(l20 * i00 + l21 * i10) * i22
    out[0, 0] = i00 * i00 + i10 * i10 + i20 * i20
    out[1, 1] = i11 * i11 + i21 * i21
    out[2, 2] = i22 * i22
    out[0, 1] = out[1, 0] = i10 * i11 + i20 * i21
    out[0, 2] = out[2, 0] = i20 * i22
    out[1, 2] = out[2, 1] = i21 * i22
    return True


@njit
def schur_reduce(H, g, damping, n_x, rows_ptr, rows, Cinv, S, s):
    """The damped system (H + diag(damping)) d = g with the landmarks (3x3 blocks after
    the first n_x columns) eliminated: the upper triangle of S [n_x, n_x] and s [n_x]
    (written; LAPACK's Cholesky with uplo U reads only that triangle) and every landmark's
    damped block inverse Cinv [T, 3, 3]. rows_ptr / rows: per landmark the columns < n_x it
    couples with, ascending (CSR). False when a landmark block is not positive definite."""
    T = Cinv.shape[0]
    for a in range(n_x):
        for c in range(a, n_x):
            S[a, c] = H[a, c]
        S[a, a] += damping[a]
        s[a] = g[a]
    C = np.empty((3, 3))
    width = 0
    for t in range(T):
        width = max(width, rows_ptr[t + 1] - rows_ptr[t])
    B = np.empty((width, 3))  # the landmark's coupling rows of H, gathered
    BC = np.empty((width, 3))  # B C⁻¹
    for t in range(T):
        lt = n_x + 3 * t
        for a in range(3):
            for c in range(3):
                C[a, c] = H[lt + a, lt + c]
            C[a, a] += damping[lt + a]
        if not _chol3_inverse(C, Cinv[t]):
            return False
        r0 = rows_ptr[t]
        n = rows_ptr[t + 1] - r0
        for u in range(n):
            ra = rows[r0 + u]
            B[u, 0], B[u, 1], B[u, 2] = H[ra, lt], H[ra, lt + 1], H[ra, lt + 2]
            for c in range(3):
                BC[u, c] = (B[u, 0] * Cinv[t, 0, c] + B[u, 1] * Cinv[t, 1, c]
                            + B[u, 2] * Cinv[t, 2, c])  # fmt: skip
            s[ra] -= BC[u, 0] * g[lt] + BC[u, 1] * g[lt + 1] + BC[u, 2] * g[lt + 2]
        for u in range(n):
            ra = rows[r0 + u]
            b0, b1, b2 = BC[u, 0], BC[u, 1], BC[u, 2]
            for w in range(u, n):
                S[ra, rows[r0 + w]] -= b0 * B[w, 0] + b1 * B[w, 1] + b2 * B[w, 2]
    return True


@njit
def schur_back(H, g, n_x, rows_ptr, rows, Cinv, dx, out):
    """out = [dx | the landmarks' steps C_t⁻¹ (g_t - B_tᵀ dx)]."""
    T = Cinv.shape[0]
    for a in range(n_x):
        out[a] = dx[a]
    for t in range(T):
        lt = n_x + 3 * t
        h0, h1, h2 = g[lt], g[lt + 1], g[lt + 2]
        for u in range(rows_ptr[t], rows_ptr[t + 1]):
            ra = rows[u]
            h0 -= H[ra, lt] * dx[ra]
            h1 -= H[ra, lt + 1] * dx[ra]
            h2 -= H[ra, lt + 2] * dx[ra]
        for a in range(3):
            out[lt + a] = Cinv[t, a, 0] * h0 + Cinv[t, a, 1] * h1 + Cinv[t, a, 2] * h2


@warm_up
def warm() -> None:
    """Every kernel once, at the types feature_problem.py passes (jit.warm)."""
    N, T = 2, 2
    R = np.tile(np.eye(3), (N, 1, 1))
    p = np.zeros((N, 3))
    L = np.array([[0.1, 0.2, 2.0], [-0.3, 0.1, 3.0]])
    prm = np.zeros((N, 2))
    obs_t = np.array([0, 1, 0, 1], np.int64)
    obs_i = np.array([0, 0, 1, 1], np.int64)
    uv, inv_sigma = np.zeros((4, 2)), np.ones(4)
    E, z3 = np.eye(3), np.zeros(3)
    col_pose, col_prm = np.array([0, 15], np.int64), np.array([30, 32], np.int64)
    col_L = np.array([34, 37], np.int64)
    aug = np.zeros((41, 41))
    projection_cost(R, p, L, obs_t, obs_i, uv, inv_sigma, E, z3, 1, 1.0)
    projection_normal(R, p, L, obs_t, obs_i, uv, inv_sigma, E, z3, 1, 1.0, col_pose, col_L, aug)
    depth = np.ones(4)
    ez = np.array([0.0, 0.0, 1.0])
    depth_cost(R, p, L, prm, obs_t, obs_i, depth, True, ez, z3, 10.0, 1, 1.0)
    depth_normal(R, p, L, prm, obs_t, obs_i, depth, True, ez, z3, 10.0, 1, 1.0, col_pose,
                 col_prm, col_L, aug)  # fmt: skip
    H = aug[:40, :40] + np.eye(40)
    g, damp = np.ones(40), np.ones(40)
    ptr, rows = np.array([0, 2, 4], np.int64), np.array([0, 15, 0, 15], np.int64)
    Cinv, S, s = np.empty((T, 3, 3)), np.empty((34, 34)), np.empty(34)
    schur_reduce(H, g, damp, 34, ptr, rows, Cinv, S, s)
    schur_back(H, g, 34, ptr, rows, Cinv, np.zeros(34), np.empty(40))
