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


@dataclass
class RowsAt:
    """The rows evaluated at one point: residuals and what their Jacobians need."""

    r: np.ndarray  # [F,2,m] residuals in pixels (padding: the repeated sample's)
    xy: np.ndarray  # [F,2,m] π(p_C)
    inv_z: np.ndarray  # [F,1,m] 1 / p_C,z
    p_C: np.ndarray  # [F,3,m]
    qc: np.ndarray  # [F,3,m] M q
    M: np.ndarray  # [F,3,3] R_C_I R_Ii_I0
    dC: np.ndarray  # [F,3] R_C_I d


class ReprojectionRows:
    """All samples of frames >= 1, padded per frame (module doc).

    frames [F]: the keyframe index of each slot (increasing); order: the sorted order of the
    given samples (by frame, stable); ``flat`` [M]: where each sorted sample sits in the
    flattened [F*m] padding (slot * m + position).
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
    ):
        frame = np.asarray(frame, dtype=np.int64).reshape(-1)
        self.order = np.argsort(frame, kind="stable")
        fs = frame[self.order]
        self.frames, slot, counts = np.unique(fs, return_inverse=True, return_counts=True)
        starts = np.cumsum(counts) - counts
        F, m = int(self.frames.size), int(counts.max()) if counts.size else 0
        self.flat = slot * m + (np.arange(fs.size) - starts[slot])
        self.counts = counts
        self.valid = np.zeros((F, m), dtype=bool)
        self.valid.reshape(-1)[self.flat] = True
        src = np.repeat(starts, m)  # padding: the frame's first sample
        src[self.flat] = np.arange(fs.size)
        self.n_regions = int(n_regions)
        self.R_I_C = np.asarray(calib.R_I_C, float)
        self.R_C_I = np.ascontiguousarray(self.R_I_C.T)
        self.p_I_C = np.asarray(calib.p_I_C, float)
        self.t_IC = self.R_C_I @ self.p_I_C
        self.f = np.array([camera.fx, camera.fy], float)
        self.f2 = self.f.reshape(1, 2, 1)
        self.c = np.array([camera.cx, camera.cy], float)
        q = np.asarray(points_C0, float)[self.order] @ self.R_I_C.T  # R_I_C p̄
        self.q = np.ascontiguousarray(q[src].reshape(F, m, 3).transpose(0, 2, 1))  # [F,3,m]
        cz = (self.c - np.asarray(pixel, float)[self.order])[src].reshape(F, m, 2)
        self.c_minus_z = np.ascontiguousarray(cz.transpose(0, 2, 1))  # [F,2,m]
        self.region = np.asarray(region, dtype=np.int64)[self.order][src].reshape(F, m)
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
        """Residuals at keyframe rotations R [N,3,3] = R_G_Ii, positions p [N,3] = p_G_Ii
        (N >= every frame index; row 0 is keyframe 0) and scales s [n²]."""
        fi = self.frame_index
        B = self.R_C_I @ R[fi].transpose(0, 2, 1)  # R_C_I R_Ii_G
        M = B @ R[0]
        dC = (B @ (p[0] - p[fi])[:, :, None])[:, :, 0]  # R_C_I d
        t = M @ self.p_I_C + dC - self.t_IC  # R_C_I (R p_I_C + d - p_I_C)
        qc = M @ self.q
        p_C = s[self.region][:, None, :] * qc
        p_C += t[:, :, None]
        inv_z = 1.0 / p_C[:, 2:3]
        xy = p_C[:, :2] * inv_z
        r = xy * self.f2
        r += self.c_minus_z
        return RowsAt(r, xy, inv_z, p_C, qc, M, dC)

    def reduced_jacobian(
        self,
        at: RowsAt,
        ds: np.ndarray,
        out: np.ndarray | None = None,
        row_scale: np.ndarray | None = None,
    ) -> np.ndarray:
        """[F,7,2,m]: per row [G_c [w]x (3) | G_c (3) | d r / d s~ of its region (1)] with
        ds = ds/ds~ [n²], each row times row_scale [F,2,m] if given. out: a buffer
        [F,>=7,2,m] whose entries [:, 4, 0] and [:, 3, 1] are zero (they are not written).

        Both pixel rows of a sample are f/z times [π_t w1 + (v: w2), -π_t w0 - (u: w2),
        (u: w1, v: -w0), (u: 1), (v: 1), -π_t, qc_t - π_t qc_z (times ds)], π = (x, y)."""
        F, m = self.shape
        J = np.zeros((F, 7, 2, m)) if out is None else out
        fz = self.f2 * at.inv_z  # [F,2,m]: f_x / z, f_y / z
        if row_scale is not None:
            fz *= row_scale
        w = at.p_C + self.t_IC[:, None]  # p_C + R_C_I p_I_C
        pw = at.xy[:, :, None, :] * w[:, None, 0:2, :]  # [F,2,2,m]: π_t w_j
        J[:, 0] = pw[:, :, 1]
        J[:, 0, 1] += w[:, 2]
        np.negative(pw[:, :, 0], out=J[:, 1])
        J[:, 1, 0] -= w[:, 2]
        J[:, 2, 0] = w[:, 1]
        np.negative(w[:, 0], out=J[:, 2, 1])
        J[:, 3, 0] = 1.0
        J[:, 4, 1] = 1.0
        np.negative(at.xy, out=J[:, 5])
        np.multiply(at.xy, at.qc[:, 2:3], out=J[:, 6])
        np.subtract(at.qc[:, :2], J[:, 6], out=J[:, 6])
        J[:, 6] *= ds[self.region][:, None, :]
        J[:, :7] *= fz[:, None]
        return J

    def pose_maps(self, at: RowsAt, out: np.ndarray | None = None) -> np.ndarray:
        """P_i [F,6,12] of the module doc (rows: reduced columns, cols: X(0), X(i)), using
        R_C_I [d]x R = [R_C_I d]x M. out: a buffer [F,6,12] whose blocks [0:3, 3:6],
        [0:3, 9:12], [3:6, 6:9] are zero (they are not written)."""
        F = self.frames.size
        P = np.zeros((F, 6, 12)) if out is None else out
        np.negative(at.M, out=P[:, 0:3, 0:3])
        P[:, 0:3, 6:9] = self.R_C_I
        np.matmul((at.dC @ _SKEW).reshape(F, 3, 3), at.M, out=P[:, 3:6, 0:3])
        P[:, 3:6, 3:6] = at.M
        P[:, 3:6, 9:12] = -self.R_C_I
        return P

    def full_jacobians(self, at: RowsAt, ds: np.ndarray) -> list[np.ndarray]:
        """[2M,6] (X(0)), [2M,6] (own pose), [2M,n²] (s~) of the valid rows, sorted order."""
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
        """[M,2] residuals of the valid rows in sorted order."""
        F, m = self.shape
        return at.r.transpose(0, 2, 1).reshape(F * m, 2)[self.flat]
