"""The ideal ingredients no real run has: a model's depths with the true relative poses
(``TruePosesModel``, real data with ground truth) and the IMU regenerated without white
noise (``noise_free_sequence``, simulated data)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from ffinit_core.errors import FFInitError
from ffinit_core.explain.results import SubstitutionNotPossible
from ffinit_core.models.base import Prediction, camera_poses, depth_maps
from ffinit_core.types import ImuData


class TruePosesModel:
    """A point-map model's depths with the true relative poses (real data with truth).

    Each cell keeps the depth z it has in its own predicted camera (models.base.depth_maps)
    and is placed on its pixel ray in the true pose: P_C0 = R_C0_Ci (z ray) + p_C0_Ci / s,
    where s (metres per predicted unit) fits the true keyframe positions to the predicted
    ones, sum(p_true . p_pred) / sum |p_pred|^2. A model without camera poses cannot be
    separated into depths and poses: the attempt reports SubstitutionNotPossible.
    """

    def __init__(self, inner: Any, sequence: Any):
        self.inner = inner
        self.sequence = sequence
        self.name = f"{getattr(inner, 'name', 'model')}+true_poses"

    def key(self) -> str:
        return f"{self.inner.key()}:true_poses"

    def predict(self, images: np.ndarray, camera: Any, t_ns: np.ndarray) -> Prediction:
        pred = self.inner.predict(images, camera, t_ns)
        z = depth_maps(pred)
        if z is None:
            raise SubstitutionNotPossible(
                f"model {pred.model} gives no camera poses: its depths cannot be kept apart"
            )
        R_true, p_true = true_relative_poses(self.sequence, np.asarray(t_ns, np.int64))
        _, p_pred = camera_poses(pred)
        denom = float(np.sum(p_pred * p_pred))
        s = float(np.sum(p_true * p_pred)) / denom if denom > 1e-12 else 0.0
        if not s > 0:
            s = float(pred.meta.get("true_scale") or 1.0)
        p_units = p_true / s
        H, W = z.shape[1:]
        u = (np.arange(W) - camera.cx) / camera.fx
        v = (np.arange(H) - camera.cy) / camera.fy
        rays = np.stack(np.broadcast_arrays(u[None, :], v[:, None], np.ones((1, 1))), -1)
        pts = np.einsum("nkl,hwl->nhwk", R_true, rays) * z[..., None] + p_units[:, None, None]
        valid = np.isfinite(z)
        pts[~valid] = 0.0
        conf = np.where(valid, np.asarray(pred.conf), 0.0).astype(np.float32)
        meta = {**pred.meta, "R_C0_Ci": R_true.tolist(), "p_C0_Ci": p_units.tolist()}
        return Prediction(pts.astype(np.float32), conf, self.name, meta)


def true_relative_poses(sequence: Any, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R_C0_Ci [N,3,3], p_C0_Ci [N,3] (m) of the keyframes from the ground truth and T_I_C."""
    gt, calib = sequence.gt, sequence.calib
    R_G_I = gt.rotation(t_ns).as_matrix()
    p_G_I = gt.position(t_ns)
    R_G_C = R_G_I @ calib.R_I_C
    p_G_C = p_G_I + R_G_I @ calib.p_I_C
    R_C0_G = R_G_C[0].T
    return R_C0_G[None] @ R_G_C, (p_G_C - p_G_C[0]) @ R_C0_G.T


#: noise-free variants of the last few sequences: id -> (the sequence, its variant or why not)
_NOISE_FREE: dict[int, tuple[Any, Any]] = {}
_NOISE_FREE_KEEP = 4


def noise_free_sequence(sequence: Any) -> Any | str:
    """The sequence with its IMU regenerated from its spec without white noise (same motion,
    same biases and bias walk: the simulator draws them from streams of their own), or the
    reason it cannot be: no spec, a spec without noise, an IMU that is not the spec's.
    Kept for the last few sequences (a replayed trajectory's spline fit takes a second)."""
    hit = _NOISE_FREE.get(id(sequence))
    if hit is not None and hit[0] is sequence:
        return hit[1]
    got = _noise_free(sequence)
    _NOISE_FREE[id(sequence)] = (sequence, got)
    while len(_NOISE_FREE) > _NOISE_FREE_KEEP:
        _NOISE_FREE.pop(next(iter(_NOISE_FREE)))
    return got


def _noise_free(sequence: Any) -> Any | str:
    spec = getattr(sequence, "spec", None)
    if not spec:
        return "not a simulated sequence (no spec to regenerate its IMU from)"
    flags = dict(spec.get("imu") or {})
    if flags.get("noise") is False:
        return "the spec's IMU has no noise"
    from ffinit_core.sim.generate import spec_imu_variants

    root = Path(getattr(sequence, "root", "."))
    gt_file = (spec.get("trajectory") or {}).get("gt_file")
    base = root.parent if gt_file and (root.parent / gt_file).exists() else root
    try:
        same, clean = (v.imu for v in spec_imu_variants(spec, [{}, {"noise": False}], base))
    except (FFInitError, OSError, KeyError, ValueError) as exc:
        return f"its spec cannot be replayed ({exc})"
    imu = sequence.imu
    if not (
        np.array_equal(same.t_ns, imu.t_ns)
        and np.allclose(same.gyro, imu.gyro, atol=1e-6)
        and np.allclose(same.accel, imu.accel, atol=1e-5)
    ):
        return "its IMU is not the one its spec gives (changed after simulation)"
    return dataclasses.replace(sequence, imu=ImuData(clean.t_ns, clean.gyro, clean.accel))
