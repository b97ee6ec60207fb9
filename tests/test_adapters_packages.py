"""VGGT and Pi3X adapters end to end against stand-in packages with the projects' interfaces.

The real projects are not installable here (not on PyPI, no weights), so small stand-ins
with the same module paths, call signatures and output layouts (documented in the projects'
READMEs and examples) return a known scene: a plane seen from known poses, in a world that
is not C0. The adapters must import them, load ``--weights``, feed [0, 1] RGB on the model
grid (Pi3X: with the grid's K) and hand back the plane in C0. torch is a test dependency
(tests/run.sh); the refusal without it is tested in test_no_torch.py.
"""

from __future__ import annotations

import sys
import textwrap

import numpy as np
import pytest

from ffinit_core.camera import PinholeGrid
from ffinit_core.models.adapters import make_real_model
from ffinit_core.models.adapters.common import ModelUnavailable

GRID = PinholeGrid("test14", 42, 28, 30.0, 31.0, 21.0, 14.0)
PLANE_N = np.array([0.1, -0.2, 1.0]) / np.linalg.norm([0.1, -0.2, 1.0])
PLANE_D = 2.5

SCENE = textwrap.dedent(
    """
    import numpy as np
    from scipy.spatial.transform import Rotation

    N_ = np.array([0.1, -0.2, 1.0]) / np.linalg.norm([0.1, -0.2, 1.0])
    D_ = 2.5
    K_ = np.array([[30.0, 0, 21.0], [0, 31.0, 14.0], [0, 0, 1]])

    def scene(S, H, W):
        '''T_W_Ci (world not C0), local points, world points of the plane n.p = d (in C0).'''
        rng = np.random.default_rng(0)
        T_W_C0 = np.eye(4)
        T_W_C0[:3, :3] = Rotation.from_rotvec([0.3, -0.5, 0.2]).as_matrix()
        T_W_C0[:3, 3] = [1.0, -2.0, 0.5]
        u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
        rays = np.stack([(u - K_[0, 2]) / K_[0, 0], (v - K_[1, 2]) / K_[1, 1], np.ones_like(u)], -1)
        T_W, local, world = [], [], []
        for i in range(S):
            T = np.eye(4)
            if i:
                T[:3, :3] = Rotation.from_rotvec(rng.normal(scale=0.05, size=3)).as_matrix()
                T[:3, 3] = rng.normal(scale=0.1, size=3)
            n_i, d_i = T[:3, :3].T @ N_, D_ - N_ @ T[:3, 3]
            p = rays * (d_i / (rays @ n_i))[..., None]
            TW = T_W_C0 @ T
            T_W.append(TW)
            local.append(p)
            world.append(p @ TW[:3, :3].T + TW[:3, 3])
        return np.array(T_W), np.array(local), np.array(world)
    """
)

VGGT_MODEL = textwrap.dedent(
    """
    import numpy as np, torch
    from vggt._scene import scene

    class VGGT(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.w = torch.nn.Parameter(torch.zeros(3))

        def forward(self, images):
            S, C, H, W = images.shape
            assert C == 3 and float(images.min()) >= 0 and float(images.max()) <= 1
            T_W, local, world = scene(S, H, W)
            t = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float32))[None]
            return {
                "world_points": t(world) + self.w.sum(),
                "world_points_conf": t(np.full((S, H, W), 2.5)),
                "depth": t(local[..., 2:3]),
                "depth_conf": t(np.full((S, H, W), 2.5)),
                "pose_enc": t(np.zeros((S, 9))),
            }
    """
)

VGGT_POSE = textwrap.dedent(
    """
    import numpy as np, torch
    from vggt._scene import scene, K_

    def pose_encoding_to_extri_intri(pose_enc, image_size_hw):
        S = pose_enc.shape[1]
        T_W, _, _ = scene(S, *image_size_hw)
        w2c = np.linalg.inv(T_W)[:, :3, :]
        return (torch.as_tensor(w2c[None], dtype=torch.float32),
                torch.as_tensor(np.broadcast_to(K_, (1, S, 3, 3)).copy(), dtype=torch.float32))
    """
)

PI3X_MODEL = textwrap.dedent(
    """
    import numpy as np, torch
    from pi3._scene import scene

    LAST = {}

    class Pi3X(torch.nn.Module):
        def __init__(self, use_multimodal=True):
            super().__init__()
            self.use_multimodal = use_multimodal
            self.w = torch.nn.Parameter(torch.zeros(3))

        def forward(self, imgs, intrinsics=None, **kw):
            B, S, C, H, W = imgs.shape
            assert B == 1 and C == 3
            LAST["intrinsics"] = None if intrinsics is None else intrinsics.numpy().copy()
            T_W, local, world = scene(S, H, W)
            t = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float32))[None]
            return {
                "points": t(world) + self.w.sum(),
                "local_points": t(local),
                "camera_poses": t(T_W),
                "conf": t(np.zeros((S, H, W, 1))),  # logit 0 -> sigmoid 0.5
            }
    """
)


@pytest.fixture
def stand_ins(tmp_path, monkeypatch):
    files = {
        "vggt/__init__.py": "",
        "vggt/_scene.py": SCENE,
        "vggt/models/__init__.py": "",
        "vggt/models/vggt.py": VGGT_MODEL,
        "vggt/utils/__init__.py": "",
        "vggt/utils/pose_enc.py": VGGT_POSE,
        "pi3/__init__.py": "",
        "pi3/_scene.py": SCENE,
        "pi3/models/__init__.py": "",
        "pi3/models/pi3x.py": PI3X_MODEL,
    }
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    for name in list(sys.modules):
        if name.split(".")[0] in ("vggt", "pi3"):
            del sys.modules[name]


def _weights(tmp_path, name):
    import torch

    path = tmp_path / f"{name}.pt"
    torch.save({"w": torch.zeros(3)}, path)
    return path


def _images(n=3):
    return np.random.default_rng(0).integers(0, 255, (n, GRID.height, GRID.width), np.uint8)


def _on_plane(points):
    return float(np.max(np.abs(points.reshape(-1, 3).astype(float) @ PLANE_N - PLANE_D)))


@pytest.mark.parametrize("spec", ["vggt", "pi3"])
def test_adapter_through_the_package_interface(spec, stand_ins, tmp_path):
    with pytest.raises(ModelUnavailable, match="--weights"):  # never downloads by itself
        make_real_model(spec, device="cpu")
    model = make_real_model(spec, weights=_weights(tmp_path, spec), device="cpu")
    assert model.key() == f"{spec}:{spec}.pt"
    t_ns = np.array([0, 125_000_000, 250_000_000])
    pred = model.predict(_images(), GRID, t_ns)
    assert pred.points_C0.shape == (3, GRID.height, GRID.width, 3)
    assert np.all(pred.conf > 0)
    assert _on_plane(pred.points_C0) < 1e-4
    expected_conf = 2.5 if spec == "vggt" else 2.0  # pi3: 1 + exp(0)
    assert np.allclose(pred.conf, expected_conf)
    assert pred.meta["t_ns"] == t_ns.tolist()
    if spec == "pi3":
        from pi3.models.pi3x import LAST

        assert np.allclose(LAST["intrinsics"][0, 0], GRID.K)  # given the model-grid K


def test_vggt_depth_head_option_gives_the_same_plane(stand_ins, tmp_path):
    model = make_real_model(
        "vggt", weights=_weights(tmp_path, "vggt"), device="cpu", source="depth"
    )
    pred = model.predict(_images(), GRID, np.arange(3))
    assert _on_plane(pred.points_C0) < 1e-4
