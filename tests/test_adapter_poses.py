"""The real adapters give the baselines their camera poses (Prediction.meta R_C0_Ci, p_C0_Ci):
on constructed outputs (test_adapters' plane seen by known cameras, the model's world
anchored elsewhere) they are the known relative poses, and the depth the baselines take
from them (z of each map in its own camera) is the plane's true depth."""

from __future__ import annotations

import numpy as np
from test_adapters import GRID, N, _plane_depth, _poses, _world

from ffinit_core.models.adapters import convert as cv
from ffinit_core.models.adapters.da3 import DA3Adapter
from ffinit_core.models.adapters.pi3 import Pi3XAdapter
from ffinit_core.models.adapters.vggt import VGGTAdapter
from ffinit_core.models.base import Prediction, camera_poses, depth_maps


def _check(points, conf, meta, T_C0_Ci, depth):
    R, p = camera_poses(Prediction(points, conf, "x", meta))
    assert np.abs(R - T_C0_Ci[:, :3, :3]).max() < 1e-9
    assert np.abs(p - T_C0_Ci[:, :3, 3]).max() < 1e-9
    z = depth_maps(Prediction(points, conf, "x", meta))
    ok = conf > 0
    assert ok.mean() > 0.99 and np.abs(z[ok] / depth[ok] - 1).max() < 1e-5  # float32 maps


def test_da3_vggt_and_pi3_report_the_relative_camera_poses():
    T_C0_Ci = _poses(8)
    depth = _plane_depth(T_C0_Ci, GRID.K, GRID.height, GRID.width)
    T_W_Ci = _world(9) @ T_C0_Ci  # the model's world anchored elsewhere
    w2c = cv.invert_rigid(T_W_Ci)
    conf = np.full(depth.shape, 2.0)
    raw = {"depth": depth, "depth_conf": conf, "extrinsics": w2c[:, :3, :],
           "intrinsics": np.broadcast_to(GRID.K, (N, 3, 3))}  # fmt: skip
    _check(*DA3Adapter.convert(raw, GRID), T_C0_Ci, depth)
    local = cv.unproject_depth(depth, GRID.K)
    world = np.stack([cv.apply_transform(T_W_Ci[i], local[i]) for i in range(N)])
    raw = {"world_points": world, "world_points_conf": conf, "extrinsics": w2c[:, :3, :]}
    _check(*VGGTAdapter.convert(raw, GRID), T_C0_Ci, depth)
    raw = {"points": world, "local_points": local, "camera_poses": T_W_Ci,
           "conf": np.zeros(depth.shape)}  # fmt: skip
    _check(*Pi3XAdapter.convert(raw, GRID), T_C0_Ci, depth)
