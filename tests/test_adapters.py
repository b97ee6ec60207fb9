"""Real-model adapters: their conversion to the protocol on known geometric cases.

A plane seen by moving cameras must come out on that plane in C0; anchoring the model's
world at another frame must not change anything; confidences map to the VGGT scale with
invalid cells 0; outputs land on the model grid.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ffinit_core.camera import PinholeGrid
from ffinit_core.errors import ConfigError
from ffinit_core.models.adapters import convert as cv
from ffinit_core.models.adapters import make_real_model
from ffinit_core.models.adapters.common import ModelUnavailable
from ffinit_core.models.adapters.da3 import DA3Adapter
from ffinit_core.models.adapters.pi3 import Pi3XAdapter
from ffinit_core.models.adapters.vggt import VGGTAdapter

GRID = PinholeGrid("test", 56, 42, 40.0, 41.0, 28.0, 21.0)
N = 4


def _poses(seed: int = 0) -> np.ndarray:
    """T_C0_Ci [N,4,4]: small rotations and translations, frame 0 = identity."""
    rng = np.random.default_rng(seed)
    T = np.tile(np.eye(4), (N, 1, 1))
    for i in range(1, N):
        T[i, :3, :3] = Rotation.from_rotvec(rng.normal(scale=0.08, size=3)).as_matrix()
        T[i, :3, 3] = rng.normal(scale=0.1, size=3)
    return T


# plane in C0: n . p = d
PLANE_N = np.array([0.1, -0.2, 1.0]) / np.linalg.norm([0.1, -0.2, 1.0])
PLANE_D = 2.5


def _plane_depth(T_C0_Ci: np.ndarray, K: np.ndarray, h: int, w: int) -> np.ndarray:
    """True z-depth of the plane in every camera: ray r (z=1) hits where n.(R r z + t) = d."""
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    depth = np.empty((len(T_C0_Ci), h, w))
    for i, T in enumerate(T_C0_Ci):
        n_i = T[:3, :3].T @ PLANE_N  # plane normal in Ci
        d_i = PLANE_D - PLANE_N @ T[:3, 3]
        depth[i] = d_i / (rays @ n_i)
    return depth


def _world(seed: int = 1) -> np.ndarray:
    """T_W_C0 of an arbitrary model world (the model anchors wherever it likes)."""
    rng = np.random.default_rng(seed)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
    T[:3, 3] = rng.normal(size=3) * 3
    return T


def _on_plane(points: np.ndarray) -> float:
    return float(np.max(np.abs(points.reshape(-1, 3) @ PLANE_N - PLANE_D)))


def test_da3_plane_depth_gives_points_on_the_plane_in_C0():
    T_C0_Ci = _poses()
    depth = _plane_depth(T_C0_Ci, GRID.K, GRID.height, GRID.width)
    T_W_Ci = _world() @ T_C0_Ci  # model world anchored elsewhere
    raw = {
        "depth": depth,
        "depth_conf": np.full(depth.shape, 2.0),
        "extrinsics": cv.invert_rigid(T_W_Ci)[:, :3, :],  # DA3 gives w2c as 3x4
        "intrinsics": np.broadcast_to(GRID.K, (N, 3, 3)),
    }
    points, conf, _ = DA3Adapter.convert(raw, GRID)
    assert points.shape == (N, GRID.height, GRID.width, 3) and points.dtype == np.float32
    assert _on_plane(points) < 1e-4 * PLANE_D  # float32 output
    # frame 0 points lie on their own pixel rays
    px = GRID.project(points[0].reshape(-1, 3).astype(float))
    u, v = np.meshgrid(np.arange(GRID.width), np.arange(GRID.height))
    assert np.max(np.abs(px - np.stack([u.ravel(), v.ravel()], -1))) < 1e-3
    assert np.all(conf == 2.0)


def test_anchoring_at_another_frame_moves_points_by_the_known_transform():
    rng = np.random.default_rng(3)
    pts_C0 = rng.normal(size=(N, 5, 7, 3)) + [0, 0, 4]
    T_W_C0 = _world(2)
    pts_W = cv.apply_transform(T_W_C0, pts_C0)
    assert np.allclose(cv.world_points_to_C0(pts_W, T_W_C0), pts_C0, atol=1e-12)
    # the same points in a world anchored at frame 2 instead
    T_C0_Ci = _poses(4)
    local = np.stack([cv.apply_transform(cv.invert_rigid(T_C0_Ci[i]), pts_C0[i]) for i in range(N)])
    T_C2_C0 = cv.invert_rigid(T_C0_Ci[2])
    got = cv.camera_points_to_C0(local, T_C2_C0 @ T_C0_Ci)
    assert np.allclose(got, pts_C0, atol=1e-12)


def test_pi3_reanchors_world_points_and_maps_logits():
    T_C0_Ci = _poses(5)
    depth = _plane_depth(T_C0_Ci, GRID.K, GRID.height, GRID.width)
    local = cv.unproject_depth(depth, GRID.K)
    T_W_Ci = _world(6) @ T_C0_Ci
    world = np.stack([cv.apply_transform(T_W_Ci[i], local[i]) for i in range(N)])
    logits = np.random.default_rng(7).normal(size=(N, GRID.height, GRID.width, 1))
    local_bad = local.copy()
    local_bad[1, 3, 4, 2] = -1.0  # behind its own camera -> invalid
    world[2, 5, 6] = np.nan  # non-finite -> invalid
    raw = {"points": world, "local_points": local_bad, "camera_poses": T_W_Ci, "conf": logits}
    points, conf, meta = Pi3XAdapter.convert(raw, GRID)
    valid = conf > 0
    assert _on_plane(points[valid]) < 1e-4 * PLANE_D
    assert not valid[1, 3, 4] and not valid[2, 5, 6] and valid.sum() == valid.size - 2
    assert np.all(np.isfinite(points))
    expect = 1.0 / (1.0 - 1.0 / (1.0 + np.exp(-logits[..., 0])))  # 1 / (1 - sigmoid)
    assert np.allclose(conf[valid], expect[valid], rtol=1e-6)
    assert np.isclose(cv.conf_from_logits(0.0), 2.0) and np.isclose(
        cv.conf_from_probability(0.5), 2.0
    )


def test_vggt_points_and_depth_heads_agree_in_C0():
    T_C0_Ci = _poses(8)
    depth = _plane_depth(T_C0_Ci, GRID.K, GRID.height, GRID.width)
    local = cv.unproject_depth(depth, GRID.K)
    T_W_Ci = _world(9) @ T_C0_Ci  # VGGT's world is C0, but do not rely on it
    world = np.stack([cv.apply_transform(T_W_Ci[i], local[i]) for i in range(N)])
    conf = np.full(depth.shape, 3.0)
    raw = {
        "world_points": world,
        "world_points_conf": conf,
        "depth": depth[..., None],
        "depth_conf": conf,
        "extrinsics": cv.invert_rigid(T_W_Ci)[:, :3, :],
        "intrinsics": np.broadcast_to(GRID.K, (N, 3, 3)),
    }
    p_pts, c_pts, _ = VGGTAdapter.convert({**raw, "source": np.array("points")}, GRID)
    p_dep, _, _ = VGGTAdapter.convert({**raw, "source": np.array("depth")}, GRID)
    assert _on_plane(p_pts) < 1e-4 * PLANE_D
    assert np.max(np.abs(p_pts - p_dep)) < 1e-4
    assert np.all(c_pts == 3.0)


def test_lower_resolution_output_is_brought_to_the_model_grid():
    T_C0_Ci = _poses(10)
    h, w = GRID.height // 2, GRID.width // 2
    K_half = cv.scale_intrinsics(GRID.K, (GRID.height, GRID.width), (h, w))
    depth = _plane_depth(T_C0_Ci, K_half, h, w)
    raw = {
        "depth": depth,
        "depth_conf": np.full(depth.shape, 1.5),
        "extrinsics": cv.invert_rigid(T_C0_Ci),
        "intrinsics": np.broadcast_to(K_half, (N, 3, 3)),
    }
    points, conf, meta = DA3Adapter.convert(raw, GRID)
    assert points.shape == (N, GRID.height, GRID.width, 3) and conf.shape == points.shape[:3]
    assert _on_plane(points) < 1e-4 * PLANE_D
    assert np.allclose(meta["intrinsics_used"][0], GRID.K)  # K scaled back exactly


def test_zero_and_nonfinite_cells_get_conf_zero():
    pts = np.ones((1, 2, 2, 3))
    pts[0, 0, 0] = 0.0
    pts[0, 0, 1, 1] = np.inf
    conf = np.array([[[1.0, 1.0], [-1.0, 1.0]]])
    p, c = cv.finalize(pts, conf)
    assert c.tolist() == [[[0.0, 0.0], [0.0, 1.0]]] and np.all(np.isfinite(p))


def test_unknown_or_missing_models_say_what_to_do():
    with pytest.raises(ConfigError, match="da3, da3:<preset>, vggt or pi3"):
        make_real_model("dust3r")
    for name, hint in (("vggt", "facebookresearch/vggt"), ("pi3", "yyfz/Pi3")):
        if importlib.util.find_spec(name) is None:  # not on PyPI: say where to get it
            with pytest.raises(ModelUnavailable, match=hint):
                make_real_model(name, device="cpu")
        else:  # installed: without weights it must refuse to download
            with pytest.raises(ModelUnavailable, match="--weights"):
                make_real_model(name, device="cpu")


GRID_DA3 = PinholeGrid("test14", 70, 56, 50.0, 50.0, 35.0, 28.0)


def test_da3_small_random_weights_on_cpu(tmp_path):
    """The real network (random weights; torch and depth-anything-3 are test dependencies,
    installed by tests/run.sh) through the whole adapter; saved weights load back to the
    same output. The refusal without torch is tested in test_no_torch.py."""
    import json

    import torch
    from safetensors.torch import save_file

    torch.manual_seed(0)
    model = DA3Adapter("da3-small", device="cpu", random_init=True)
    images = np.random.default_rng(0).integers(0, 255, (3, 56, 70), dtype=np.uint8)
    t_ns = np.array([0, 125_000_000, 250_000_000])
    pred = model.predict(images, GRID_DA3, t_ns)
    assert pred.points_C0.shape == (3, 56, 70, 3) and pred.conf.shape == (3, 56, 70)
    assert np.all(pred.conf >= 0) and np.all(np.isfinite(pred.points_C0))
    valid0 = pred.conf[0] > 0
    assert valid0.mean() > 0.5
    # frame 0 in C0 = its own camera: every valid point lies on its pixel's ray of K_0
    K0 = pred.meta["intrinsics_used"][0]
    p = pred.points_C0[0][valid0].astype(float)
    u, v = np.meshgrid(np.arange(70.0), np.arange(56.0))
    uu = K0[0, 0] * p[:, 0] / p[:, 2] + K0[0, 2]
    vv = K0[1, 1] * p[:, 1] / p[:, 2] + K0[1, 2]
    assert np.max(np.abs(uu - u[valid0])) < 1e-2 and np.max(np.abs(vv - v[valid0])) < 1e-2
    # weights saved the way the package's hub wrapper saves them load back identically
    state = {f"model.{k}": v.clone() for k, v in model.net.state_dict().items()}
    save_file(state, str(tmp_path / "model.safetensors"))
    (tmp_path / "config.json").write_text(json.dumps({"model_name": "da3-small"}))
    loaded = make_real_model("da3", weights=tmp_path, device="cpu")
    assert loaded.preset == "da3-small" and loaded.key() == "da3:da3-small:model.safetensors"
    again = loaded.predict(images, GRID_DA3, t_ns)
    assert np.allclose(again.points_C0, pred.points_C0, atol=1e-5)
    with pytest.raises(ConfigError, match="multiples of the ViT patch"):
        model.predict(images[:, :55, :69], PinholeGrid("odd", 69, 55, 50, 50, 34, 27), t_ns)
