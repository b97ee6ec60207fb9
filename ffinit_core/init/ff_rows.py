"""The feature-free reprojection rows of all frames at once: residuals and Jacobians.

Sample k of frame i is the predicted point p̄_k (C0, up to scale) seen at pixel z_k of the
model grid; with s_k = eps + softplus(s~_region(k)), R = R_Ii_I0, d = R_Ii_G (p_G_I0 - p_G_Ii):

    p_C = s_k M q_k + t,   q_k = R_I_C p̄_k,  M = R_C_I R,  t = R_C_I (R p_I_C + d - p_I_C)
    r_k = f ⊙ π(p_C) + c - z_k                (pixels; π(p) = [p_x / p_z, p_y / p_z])

Samples are held **padded per frame** and coordinate-major: arrays [F, 3, m] (F frames with
samples, m the largest count; padding repeats a frame's first sample and is flagged in
``valid``), so every per-frame transform is one batched product and every coordinate slice
is contiguous; residuals are [F, 2, m].

Jacobians in a reduced form (paper supp. §VII-C, rewritten). With the tangents of gtsam's
Pose3 (T Exp([omega, v])), G_c = dπ/dp_C scaled by f (the camera-frame projection Jacobian,
[2,3]) and w = p_C + R_C_I p_I_C (the point relative to the IMU origin, in camera axes):

    d r / d[omega_0, v_0, omega_i, v_i] = [G_c [w]x | G_c] P_i        ([2,6] @ [6,12])
    P_i = [[-M, 0, R_C_I, 0], [R_C_I [d]x R, M, 0, -R_C_I]]

so per row only the six numbers of ``[G_c [w]x | G_c]`` are computed (closed forms in x, y,
1/z), and the per-frame 6x12 matrix P_i carries the rest; d r / d s~ = G_c M q_k ds_k is one
number per row (its region's column). Dense problems form normal equations in this reduced
space (6 + n² columns per frame) and map them with P_i; gtsam factors get the full [2m, 6]
blocks from ``full_jacobians``.

Optional per-sample weights c_k (the dense problem's whitening conf / sigma_px) are folded
into the constants: the evaluation gives ``ne = -c_k r_k`` directly (two products per row).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ffinit_core.types import Calibration

#: [a]x = (a @ _SKEW).reshape(3, 3) for a row vector a (Levi-Civita, one product per batch)
_SKEW = np.zeros((3, 9))
for _i, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    _SKEW[_k, 3 * _i + _j], _SKEW[_k, 3 * _j + _i] = -1.0, 1.0


#: The reduced Jacobian of every sample is linear in 15 per-sample numbers (the basis, rows
#: of RowsAt.basis): [x w1, y w1, x w0, y w0, w0, w1, w2, x, y, 1, qc_x, qc_y, qc_z, x qc_z,
#: y qc_z] with π = (x, y) and w = p_C + R_C_I p_I_C. _BASIS_TO_ROWS [14, 15] maps it to the
#: 7 columns x 2 pixel rows (row 2c + r) before the f/z scale (module doc, reduced_jacobian).
_BASIS_TO_ROWS = np.zeros((14, 15))
for (_row, _j), _c in {
    (0, 0): 1, (1, 1): 1, (1, 6): 1,  # G_c [w]x, column 0
    (2, 2): -1, (2, 6): -1, (3, 3): -1,  # column 1
    (4, 5): 1, (5, 4): -1,  # column 2
    (6, 9): 1, (9, 9): 1,  # G_c: columns 3, 4
    (10, 7): -1, (11, 8): -1,  # column 5
    (12, 10): 1, (12, 13): -1, (13, 11): 1, (13, 14): -1,  # d r / d s (before ds)
}.items():  # fmt: skip
    _BASIS_TO_ROWS[_row, _j] = _c


@dataclass
class RowsAt:
    """The rows evaluated at one point: residuals and what their Jacobians need."""

    ne: np.ndarray  # [F,2,m] -c r: the weighted residual, negated (padding: weight 0)
    basis: np.ndarray  # [F,15,m] the Jacobian basis (_BASIS_TO_ROWS); xy, qc filled
    xy: np.ndarray  # [F,2,m] π(p_C) (a view of basis)
    inv_z: np.ndarray  # [F,1,m] 1 / p_C,z
    p_C: np.ndarray  # [F,3,m]
    qc: np.ndarray  # [F,3,m] M q (a view of basis)
    M: np.ndarray  # [F,3,3] R_C_I R_Ii_I0
    dC: np.ndarray  # [F,3] R_C_I d


class JacobianBuffer:
    """A reduced-Jacobian buffer A [F, width >= 7, 2, m] (columns 0-6: the reduced Jacobian,
    the rest the caller's) and its views, made once."""

    def __init__(self, F: int, m: int, width: int = 7):
        self.A = A = np.zeros((F, width, 2, m))
        self.rows7 = A[:, :7].reshape(F, 14, m)  # a view: row 2 c + r
        self.c7, self.c6 = A[:, :7], A[:, 6]


class ReprojectionRows:
    """All samples of frames >= 1, padded per frame (module doc).

    frames [F]: the keyframe index of each slot (increasing); order: the sorted order of the
    given samples (by frame, stable); ``flat`` [M]: where each sorted sample sits in the
    flattened [F*m] padding (slot * m + position); weights [M] (given order, default 1);
    row_frame, row_region [M]: the keyframe and the region of each sorted sample.
    """

    def __init__(
        self,
        points_C0: np.ndarray,
        pixel: np.ndarray,
        region: np.ndarray,
        frame: np.ndarray,
        n_regions: int,
        calib: Calibration,
        camera: Any,
        weights: np.ndarray | None = None,
    ):
        frame = np.asarray(frame, dtype=np.int64).reshape(-1)
        self.order = np.argsort(frame, kind="stable")
        fs = frame[self.order]
        per_frame = np.bincount(fs) if fs.size else np.zeros(0, np.int64)
        self.frames = np.flatnonzero(per_frame)
        counts = per_frame[self.frames]
        F, m = int(self.frames.size), int(counts.max()) if counts.size else 0
        slot = np.repeat(np.arange(F), counts)
        starts = np.cumsum(counts) - counts
        self.flat = slot * m + (np.arange(fs.size) - starts[slot])
        self.counts = counts
        self.row_frame = fs
        self.row_region = np.asarray(region, dtype=np.int64).reshape(-1)[self.order]
        self.valid = np.zeros(F * m, dtype=bool)
        self.valid[self.flat] = True
        self.valid = self.valid.reshape(F, m)
        src = np.repeat(self.order[starts], m)  # padding: the frame's first sample
        src[self.flat] = self.order  # the given index of every padded slot
        self.n_regions = int(n_regions)
        self.R_I_C = np.asarray(calib.R_I_C, float)
        self.R_C_I = np.ascontiguousarray(self.R_I_C.T)
        self.p_I_C = np.asarray(calib.p_I_C, float)
        self.t_IC = self.R_C_I @ self.p_I_C
        self.t_IC3 = self.t_IC.reshape(1, 3, 1)
        self.f2 = np.array([camera.fx, camera.fy], float).reshape(1, 2, 1)
        c = np.array([camera.cx, camera.cy], float)
        # R_I_C p̄ and c - z, coordinate-major [F,3,m] / [F,2,m]
        q = np.asarray(points_C0, float)[src] @ self.R_I_C.T
        self.q = np.ascontiguousarray(q.reshape(F, m, 3).transpose(0, 2, 1))
        cz = c - np.asarray(pixel, float)[src]
        self.c_minus_z = np.ascontiguousarray(cz.reshape(F, m, 2).transpose(0, 2, 1))
        self.region = np.asarray(region, dtype=np.int64)[src].reshape(F, m)
        # weights: c f and c (c - z) with a minus sign, 0 on the padding
        wc = np.zeros(F * m)
        wc[self.flat] = 1.0 if weights is None else np.asarray(weights, float)[self.order]
        self.weight = wc.reshape(F, 1, m)
        self.fw = self.f2 * self.weight  # [F,2,m]
        self.neg_fw = -self.fw
        self.neg_czw = -self.c_minus_z * self.weight
        # a contiguous run of keyframes (the usual 1..N-1) is read as a slice
        f0 = int(self.frames[0]) if F else 0
        contiguous = F and np.array_equal(self.frames, np.arange(f0, f0 + F))
        self.frame_index = slice(f0, f0 + F) if contiguous else self.frames

    def __len__(self) -> int:
        return int(self.flat.size)

    @property
    def shape(self) -> tuple[int, int]:
        return self.valid.shape

    def evaluate(self, R: np.ndarray, p: np.ndarray, s: np.ndarray) -> RowsAt:
        """The rows at keyframe rotations R [N,3,3] = R_G_Ii, positions p [N,3] = p_G_Ii
        (N >= every frame index; row 0 is keyframe 0) and scales s [n²]."""
        fi = self.frame_index
        B = self.R_C_I @ R[fi].transpose(0, 2, 1)  # R_C_I R_Ii_G
        M = B @ R[0]
        dC = (B @ (p[0] - p[fi])[:, :, None])[:, :, 0]  # R_C_I d
        t = M @ self.p_I_C + dC - self.t_IC  # R_C_I (R p_I_C + d - p_I_C)
        basis = np.empty((M.shape[0], 15, self.q.shape[2]))
        basis[:, 9] = 1.0
        qc = np.matmul(M, self.q, out=basis[:, 10:13])
        p_C = s[self.region][:, None, :] * qc
        p_C += t[:, :, None]
        inv_z = 1.0 / p_C[:, 2:3]
        xy = np.multiply(p_C[:, :2], inv_z, out=basis[:, 7:9])
        ne = xy * self.neg_fw
        ne += self.neg_czw
        return RowsAt(ne, basis, xy, inv_z, p_C, qc, M, dC)

    def pixel_residuals(self, at: RowsAt) -> np.ndarray:
        """[F,2,m] residuals in pixels (unweighted)."""
        r = at.xy * self.f2
        r += self.c_minus_z
        return r

    def reduced_jacobian(
        self,
        at: RowsAt,
        ds: np.ndarray,
        buf: JacobianBuffer | None = None,
        row_scale: np.ndarray | None = None,
    ) -> np.ndarray:
        """[F,7,2,m] (buf.A): per row [G_c [w]x (3) | G_c (3) | d r / d s~ of its region],
        ds = ds/ds~ [n²]; unweighted, or times the weights and row_scale [F,2,m] if given.

        Both pixel rows of a sample are f/z times [π_t w1 + (v: w2), -π_t w0 - (u: w2),
        (u: w1, v: -w0), (u: 1), (v: 1), -π_t, qc_t - π_t qc_z (times ds)], π = (x, y):
        linear in the basis of _BASIS_TO_ROWS, so all of them are one matrix product."""
        F, m = self.shape
        b = JacobianBuffer(F, m) if buf is None else buf
        if row_scale is None:
            fz = self.f2 * at.inv_z  # [F,2,m]: f_x / z, f_y / z
        else:
            fz = self.fw * at.inv_z  # c f / z
            fz *= row_scale
        U = at.basis
        np.add(at.p_C, self.t_IC3, out=U[:, 4:7])  # w
        np.multiply(U[:, 5:3:-1, None], U[:, None, 7:9], out=U[:, 0:4].reshape(F, 2, 2, m))
        np.multiply(U[:, 7:9], U[:, 12:13], out=U[:, 13:15])  # π_t qc_z
        np.matmul(_BASIS_TO_ROWS, U, out=b.rows7)
        np.multiply(b.c7, fz[:, None], out=b.c7)
        np.multiply(b.c6, ds[self.region][:, None, :], out=b.c6)
        return b.A

    def pose_maps(self, at: RowsAt, out: np.ndarray | None = None) -> np.ndarray:
        """P_i [F,6,12] of the module doc (rows: reduced columns, cols: X(0), X(i)), using
        R_C_I [d]x R = [R_C_I d]x M. out: a buffer [F,6,12] holding the constant blocks
        (``constant_pose_maps``) and zero blocks [0:3, 3:6], [0:3, 9:12], [3:6, 6:9]."""
        F = self.frames.size
        P = self.constant_pose_maps(np.zeros((F, 6, 12))) if out is None else out
        np.negative(at.M, out=P[:, 0:3, 0:3])
        np.matmul((at.dC @ _SKEW).reshape(F, 3, 3), at.M, out=P[:, 3:6, 0:3])
        P[:, 3:6, 3:6] = at.M
        return P

    def constant_pose_maps(self, out: np.ndarray) -> np.ndarray:
        """Write the state-independent blocks of P_i (R_C_I, -R_C_I) into out [F,6,12]."""
        out[:, 0:3, 6:9] = self.R_C_I
        out[:, 3:6, 9:12] = -self.R_C_I
        return out

    def full_jacobians(self, at: RowsAt, ds: np.ndarray) -> list[np.ndarray]:
        """[2M,6] (X(0)), [2M,6] (own pose), [2M,n²] (s~) of the valid rows, sorted order,
        unweighted."""
        Jr = self.reduced_jacobian(at, ds)  # [F,7,2,m]
        F, m = self.shape
        rows = Jr.transpose(0, 3, 2, 1)  # [F,m,2,7]: sample, pixel row, column
        Jp = rows[..., :6].reshape(F, 2 * m, 6) @ self.pose_maps(at)  # [F,2m,12]
        Jp = Jp.reshape(F * m, 2, 12)[self.flat].reshape(-1, 12)
        M = self.flat.size
        JS = np.zeros((M, 2, self.n_regions))
        reg = self.region.reshape(-1)[self.flat]
        JS[np.arange(M), :, reg] = rows[..., 6].reshape(F * m, 2)[self.flat]
        return [Jp[:, :6], Jp[:, 6:], JS.reshape(2 * M, self.n_regions)]

    def sorted_residuals(self, at: RowsAt) -> np.ndarray:
        """[M,2] residuals in pixels of the valid rows in sorted order."""
        F, m = self.shape
        return self.pixel_residuals(at).transpose(0, 2, 1).reshape(F * m, 2)[self.flat]
