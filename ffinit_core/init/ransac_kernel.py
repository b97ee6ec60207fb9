"""RANSAC's inner loops compiled: the per-sample normal blocks, the batched ||g||-constrained
solve of the hypotheses, their scoring, and the local refits (init/ransac.py drives them).

The same method as init/linear.py's numpy path (its module doc): a subset's normal
equations are the masked sum of the per-sample blocks A_ik'A_ik, A_ik'b_ik; the unknowns
before g are eliminated by an LU solve with partial pivoting (numpy: LAPACK's gesv), D's
eigenvectors come from cyclic Jacobi rotations (numpy: LAPACK's syevd), λ from Newton on
the secular equation. The results agree to rounding: sums run in another order, the
eigenvectors come from another algorithm, and each system's Newton stops at its own
tolerance (the batched numpy loop runs every system until the last one has converged).
Hand-written 3x3 / 4x4 linear algebra instead of numba's LAPACK bindings: those take ~20 s
to compile, these ~2 s.

Arrays: A [2M, 7], b [2M] unweighted rows (two per sample), w [2M] their weights, depth_A
[M, 7], depth_b [M] (no depth rows: has_depth False and any [M, 7] / [M] arrays), masks
over samples [.., M] (bool).
"""

from __future__ import annotations

import math

import numpy as np

from ffinit_core.jit import njit, warm_up

N_STATE = 7
_BLOCK = 4  # [s, v]: eliminated before the 3x3 problem in g


@njit
def sample_blocks(A_w, b_w):
    """outer [M, 7, 7] = A_ik'A_ik and rhs [M, 7] = A_ik'b_ik of the weighted rows."""
    M = A_w.shape[0] // 2
    n = A_w.shape[1]
    outer = np.empty((M, n, n))
    rhs = np.empty((M, n))
    for k in range(M):
        a0, a1 = A_w[2 * k], A_w[2 * k + 1]
        b0, b1 = b_w[2 * k], b_w[2 * k + 1]
        for i in range(n):
            for j in range(n):
                outer[k, i, j] = a0[i] * a0[j] + a1[i] * a1[j]
            rhs[k, i] = a0[i] * b0 + a1[i] * b1
    return outer, rhs


@njit
def _masked_normal(outer, rhs, mask, N, r):
    """N, r (overwritten) = the sums of the blocks of the samples in mask."""
    N[:] = 0.0
    r[:] = 0.0
    n = N.shape[0]
    for k in range(mask.shape[0]):
        if mask[k]:
            for i in range(n):
                for j in range(n):
                    N[i, j] += outer[k, i, j]
                r[i] += rhs[k, i]


@njit
def _lu_solve(A, B):
    """X with A X = B for a small square A (LU with partial pivoting, the algorithm of
    LAPACK's gesv); A and B are overwritten. Returns (X, det(A)); det 0 when a pivot is 0
    (then X is not computed)."""
    n = A.shape[0]
    det = 1.0
    for c in range(n):
        piv = c
        for i in range(c + 1, n):
            if abs(A[i, c]) > abs(A[piv, c]):
                piv = i
        if A[piv, c] == 0.0:
            return B, 0.0
        if piv != c:
            det = -det
            for j in range(n):
                A[c, j], A[piv, j] = A[piv, j], A[c, j]
            for j in range(B.shape[1]):
                B[c, j], B[piv, j] = B[piv, j], B[c, j]
        det *= A[c, c]
        inv = 1.0 / A[c, c]
        for i in range(c + 1, n):
            f = A[i, c] * inv
            A[i, c] = f
            for j in range(c + 1, n):
                A[i, j] -= f * A[c, j]
    for j in range(B.shape[1]):  # L y = B (unit diagonal), then U x = y
        for i in range(n):
            v = B[i, j]
            for c in range(i):
                v -= A[i, c] * B[c, j]
            B[i, j] = v
        for i in range(n - 1, -1, -1):
            v = B[i, j]
            for c in range(i + 1, n):
                v -= A[i, c] * B[c, j]
            B[i, j] = v / A[i, i]
    return B, det


@njit
def _rotate(A, V, p, q):
    """One Jacobi rotation zeroing A[p, q] (A symmetric 3x3, V the accumulated vectors)."""
    apq = A[p, q]
    if apq == 0.0:
        return
    theta = (A[q, q] - A[p, p]) / (2.0 * apq)
    t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
    if theta < 0.0:
        t = -t
    c = 1.0 / math.sqrt(t * t + 1.0)
    sn = t * c
    for k in range(3):  # A <- A G, then A <- G' A, V <- V G
        akp, akq = A[k, p], A[k, q]
        A[k, p] = c * akp - sn * akq
        A[k, q] = sn * akp + c * akq
    for k in range(3):
        apk, aqk = A[p, k], A[q, k]
        A[p, k] = c * apk - sn * aqk
        A[q, k] = sn * apk + c * aqk
    A[p, q] = 0.0
    A[q, p] = 0.0
    for k in range(3):
        vkp, vkq = V[k, p], V[k, q]
        V[k, p] = c * vkp - sn * vkq
        V[k, q] = sn * vkp + c * vkq


@njit
def _eigh3(D):
    """Eigenvalues (ascending) and eigenvectors (columns) of a symmetric 3x3 matrix, by
    cyclic Jacobi rotations until the off-diagonal is below rounding."""
    A = D.copy()
    V = np.zeros((3, 3))
    scale = 0.0
    for i in range(3):
        V[i, i] = 1.0
        for j in range(3):
            scale = max(scale, abs(A[i, j]))
    for _ in range(50):
        if not abs(A[0, 1]) + abs(A[0, 2]) + abs(A[1, 2]) > 1e-17 * scale:
            break
        _rotate(A, V, 0, 1)
        _rotate(A, V, 0, 2)
        _rotate(A, V, 1, 2)
    order = np.zeros(3, np.int64)  # ascending, by hand (3 values)
    a, b, c = A[0, 0], A[1, 1], A[2, 2]
    i0 = 0 if (a <= b and a <= c) else (1 if b <= c else 2)
    i2 = 2 if (c >= a and c >= b and i0 != 2) else (1 if (b >= a and i0 != 1) else 0)
    if i2 == i0:
        i2 = 2 if i0 != 2 else 1
    order[0], order[2] = i0, i2
    order[1] = 3 - i0 - i2
    w = np.empty(3)
    Q = np.empty((3, 3))
    for j in range(3):
        w[j] = A[order[j], order[j]]
        for i in range(3):
            Q[i, j] = V[i, order[j]]
    return w, Q


@njit
def _secular(D, d, gravity, lam0, use_lam0):
    """(g, λ): the minimiser of g'Dg - 2d'g on |g| = gravity (linear._secular_g)."""
    lam_D, Q = _eigh3(D)
    e = np.empty(3)
    for j in range(3):
        e[j] = Q[0, j] * d[0] + Q[1, j] * d[1] + Q[2, j] * d[2]
    en = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    lo = lam_D[0] - en / gravity
    cap = lam_D[0] - 1e-15 * max(1.0, abs(lam_D[0]))
    lam = lam0 if (use_lam0 and math.isfinite(lam0) and lam0 < cap) else lo
    tol = 1e-13 * max(1.0, max(abs(lo), abs(cap)))
    for _ in range(40):
        f = 0.0
        fp = 0.0
        for j in range(3):
            den = lam_D[j] - lam
            qj = e[j] / den
            f += qj * qj
            fp += qj * qj / den
        new = min(lam + f * (1.0 - math.sqrt(f) / gravity) / fp, cap)
        step = abs(new - lam)
        lam = new
        if not step > tol:
            break
    y = np.empty(3)
    for j in range(3):
        den = lam_D[j] - lam
        if abs(den) < 1e-300:
            den = 1e-300
        y[j] = e[j] / den
    g = np.empty(3)
    for i in range(3):
        g[i] = Q[i, 0] * y[0] + Q[i, 1] * y[1] + Q[i, 2] * y[2]
    nrm = math.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2])
    f = gravity / (nrm if nrm > 0 else 1.0)
    for i in range(3):
        g[i] *= f
    return g, lam


@njit
def solve_normal(N, r, gravity, lam0, use_lam0):
    """(x, λ) minimising x'Nx - 2r'x subject to |x[-3:]| = gravity: the unknowns before g
    eliminated (Schur complement), then _secular; λ starts at lam0 when use_lam0 (else the
    safe bracket). Raises on a singular block (numpy's LinAlgError)."""
    n = N.shape[0]
    k = n - 3
    N11 = np.empty((k, k))
    rhs = np.empty((k, 4))
    for i in range(k):
        for j in range(k):
            N11[i, j] = N[i, j]
        for j in range(3):
            rhs[i, j] = N[i, k + j]
        rhs[i, 3] = r[i]
    sol, det = _lu_solve(N11, rhs)  # [X12 | y1]
    if det == 0.0:
        raise np.linalg.LinAlgError("Singular matrix")
    D = np.empty((3, 3))
    d = np.empty(3)
    for i in range(3):
        for j in range(3):
            v = N[k + i, k + j]
            for c in range(k):
                v -= N[k + i, c] * sol[c, j]
            D[i, j] = v
        v = r[k + i]
        for c in range(k):
            v -= N[k + i, c] * sol[c, 3]
        d[i] = v
    for i in range(3):  # D = (D + D') / 2
        for j in range(i + 1, 3):
            D[i, j] = D[j, i] = 0.5 * (D[i, j] + D[j, i])
    g, lam = _secular(D, d, gravity, lam0, use_lam0)
    x = np.empty(n)
    for c in range(k):
        x[c] = sol[c, 3] - (sol[c, 0] * g[0] + sol[c, 1] * g[1] + sol[c, 2] * g[2])
    for j in range(3):
        x[k + j] = g[j]
    return x, lam


@njit
def solve_subsets(outer, rhs, masks, gravity):
    """X [B, 7], λ [B] of the subsets masks [B, M] (linear.solve_constrained_batch): NaN rows
    where the [s, v] block is singular (relative determinant <= 1e-13); Newton from λ = 0."""
    B = masks.shape[0]
    n = outer.shape[1]
    X = np.empty((B, n))
    lam = np.empty(B)
    N = np.empty((n, n))
    r = np.empty(n)
    N11 = np.empty((_BLOCK, _BLOCK))
    none = np.empty((_BLOCK, 0))
    for h in range(B):
        for j in range(n):
            X[h, j] = np.nan
        lam[h] = np.nan
        _masked_normal(outer, rhs, masks[h], N, r)
        scale = 1e-300
        for i in range(_BLOCK):
            scale = max(scale, abs(N[i, i]))
        for i in range(_BLOCK):
            for j in range(_BLOCK):
                N11[i, j] = N[i, j] / scale
        _, det = _lu_solve(N11, none)
        if not abs(det) > 1e-13:
            continue
        x, lam[h] = solve_normal(N, r, gravity, 0.0, True)
        for j in range(n):
            X[h, j] = x[j]
    return X, lam


@njit
def classify(A, b, depth_A, depth_b, has_depth, x, tau, min_depth, max_angle, inl, res):
    """Inliers inl [M] (written) of solution x [7] (ransac.inlier_mask) and their residual
    norms res [M] (written); returns (inlier count, sum of the inliers' residuals)."""
    M = inl.shape[0]
    n = x.shape[0]
    count = 0
    total = 0.0
    for k in range(M):
        r0 = -b[2 * k]
        r1 = -b[2 * k + 1]
        for c in range(n):
            r0 += A[2 * k, c] * x[c]
            r1 += A[2 * k + 1, c] * x[c]
        rk = math.sqrt(r0 * r0 + r1 * r1)
        res[k] = rk
        ok = rk < tau
        if ok and has_depth:
            z = -depth_b[k]
            for c in range(n):
                z += depth_A[k, c] * x[c]
            ok = z > min_depth and rk < max_angle * z
        inl[k] = ok
        if ok:
            count += 1
            total += rk
    return count, total


@njit
def score_hypotheses(A, b, depth_A, depth_b, has_depth, X, tau, min_depth, max_angle):
    """Per hypothesis: inliers [B, M], residual norms [B, M], inlier count [B] and mean
    inlier residual [B] (inf without inliers): ransac._scores of inlier_mask. The same
    arithmetic per (hypothesis, sample) as classify, the hypotheses in the inner loop."""
    B, M, n = X.shape[0], A.shape[0] // 2, X.shape[1]
    XT = np.ascontiguousarray(X.T)
    inl = np.empty((B, M), np.bool_)
    res = np.empty((B, M))
    cnt = np.zeros(B, np.int64)
    total = np.zeros(B)
    r0, r1, z = np.empty(B), np.empty(B), np.empty(B)
    for k in range(M):
        for h in range(B):
            r0[h] = -b[2 * k]
            r1[h] = -b[2 * k + 1]
            z[h] = -depth_b[k]
        for c in range(n):
            a0, a1, ad = A[2 * k, c], A[2 * k + 1, c], depth_A[k, c]
            for h in range(B):
                x = XT[c, h]
                r0[h] += a0 * x
                r1[h] += a1 * x
                z[h] += ad * x
        for h in range(B):
            rk = math.sqrt(r0[h] * r0[h] + r1[h] * r1[h])
            res[h, k] = rk
            ok = rk < tau
            if ok and has_depth:
                ok = z[h] > min_depth and rk < max_angle * z[h]
            inl[h, k] = ok
            if ok:
                cnt[h] += 1
                total[h] += rk
    mean = np.empty(B)
    for h in range(B):
        mean[h] = total[h] / cnt[h] if cnt[h] > 0 else np.inf
    return inl, res, cnt, mean


@njit
def refit_rms(outer, rhs, A_w, b_w, masks, gravity):
    """RMS weighted row residual over each mask's samples after the constrained refit on
    them (ransac._refit_rms); inf where the refit is singular or the mask empty."""
    X, _ = solve_subsets(outer, rhs, masks, gravity)
    B, M = masks.shape
    n = A_w.shape[1]
    out = np.empty(B)
    for h in range(B):
        cnt = 0
        total = 0.0
        for k in range(M):
            if masks[h, k]:
                cnt += 1
                for row in range(2 * k, 2 * k + 2):
                    v = -b_w[row]
                    for c in range(n):
                        v += A_w[row, c] * X[h, c]
                    total += v * v
        rms = math.sqrt(total / max(2 * cnt, 1))
        out[h] = rms if (cnt > 0 and math.isfinite(rms)) else np.inf
    return out


@njit
def local_refit(outer, rhs, A, b, depth_A, depth_b, has_depth, mask, gravity, lam, tau,
                min_depth, max_angle, min_count, refits):  # fmt: skip
    """LO-RANSAC (ransac._local_refit): refit on the mask, re-classify, at most refits
    times, until the set is stable or would fall below min_count inliers. Returns the mask,
    the refit on exactly that mask and whether there is one (False: the last refit was on
    another mask, or there was none)."""
    M = mask.shape[0]
    n = outer.shape[1]
    N = np.empty((n, n))
    r = np.empty(n)
    new = np.empty(M, np.bool_)
    res = np.empty(M)
    x = np.empty(n)
    has_x = False
    for _ in range(refits):
        size = 0
        for k in range(M):
            size += mask[k]
        if size < 3:
            break
        _masked_normal(outer, rhs, mask, N, r)
        x, lam = solve_normal(N, r, gravity, lam, True)
        has_x = True
        count, _ = classify(A, b, depth_A, depth_b, has_depth, x, tau, min_depth, max_angle,
                            new, res)  # fmt: skip
        same = True
        for k in range(M):
            if new[k] != mask[k]:
                same = False
                break
        if same or count < min_count:
            return mask, x, True
        mask = new.copy()  # the caller's mask is never written
        has_x = False
    return mask, x, has_x


@warm_up
def warm() -> None:
    """Every kernel once, at the types ransac.py passes (jit.warm)."""
    rng = np.random.default_rng(0)
    M = 6
    A, b = rng.standard_normal((2 * M, N_STATE)), rng.standard_normal(2 * M)
    dA, db = rng.standard_normal((M, N_STATE)), rng.standard_normal(M)
    outer, rhs = sample_blocks(A, b)
    masks = np.ones((2, M), np.bool_)
    X, lam = solve_subsets(outer, rhs, masks, 9.81)
    score_hypotheses(A, b, dA, db, True, X, 0.1, 0.1, 0.02)
    refit_rms(outer, rhs, A, b, masks, 9.81)
    local_refit(outer, rhs, A, b, dA, db, True, masks[0].copy(), 9.81, 0.0, 0.1, 0.1, 0.02,
                3.0, 3)  # fmt: skip
