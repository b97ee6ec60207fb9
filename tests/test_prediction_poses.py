"""The prediction's camera poses and per-keyframe depth (models.base.camera_poses,
depth_maps; the emulator's camera head): against the simulator's true poses and depth, and
the camera head's error leaves the point maps (FF's input) untouched."""

from __future__ import annotations

import numpy as np
import pytest

from ffinit_core.camera import model_grid_for
from ffinit_core.init.window import keyframe_positions, load_keyframe_images
from ffinit_core.models.base import camera_poses, depth_maps
from ffinit_core.models.emulator import Emulator


@pytest.fixture(scope="module")
def seq(sim_seq):
    return sim_seq()  # the shared 3 s TUM-VI room


def _keyframes(seq, start: int, n_frames: int = 11):
    kf = start + keyframe_positions(n_frames, 5)
    return kf, seq.frames.t_ns[kf].astype(np.int64), load_keyframe_images(seq, kf)


def _true_poses(seq, t_ns):
    R_G_I = seq.gt.rotation(t_ns).as_matrix()
    p_G_I = seq.gt.position(t_ns)
    R_G_C = R_G_I @ seq.calib.R_I_C
    p_G_C = p_G_I + R_G_I @ seq.calib.p_I_C
    return R_G_C[0].T @ R_G_C, (p_G_C - p_G_C[0]) @ R_G_C[0]


def test_perfect_camera_poses_are_the_true_ones_at_the_predicted_scale(seq):
    kf, t, imgs = _keyframes(seq, 10)
    pred = Emulator(seq, "perfect").predict(imgs, model_grid_for(seq), t)
    R, p = camera_poses(pred)
    R_true, p_true = _true_poses(seq, t)
    assert np.abs(R - R_true).max() < 1e-9
    assert np.abs(p * pred.meta["true_scale"] - p_true).max() < 1e-6


def test_perfect_depth_maps_are_the_true_depth(seq):
    kf, t, imgs = _keyframes(seq, 20)
    grid, raw = model_grid_for(seq), seq.calib.camera
    pred = Emulator(seq, "perfect").predict(imgs, grid, t)
    z = depth_maps(pred) * pred.meta["true_scale"]
    rays = grid.unproject(grid.pixel_grid())
    px = np.rint(raw.project(rays)).astype(int)  # the raw pixel nearest to each grid cell
    for i, f in enumerate(kf):
        d = seq.frames.load_depth(int(f))
        ok = np.isfinite(z[i].ravel())
        u, v = px[ok, 0], px[ok, 1]
        true = d[v, u]
        good = true > 0
        rel = np.abs(z[i].ravel()[ok][good] / true[good] - 1)
        # nearest raw pixel vs the grid cell's own ray: ~0.5 px apart (measured median 0.05 %)
        assert np.median(rel) < 0.005 and ok.sum() > 0.5 * z[i].size


def test_camera_head_error_changes_the_poses_not_the_maps(seq):
    grid = model_grid_for(seq)
    no_head = {"head_rot_deg": 0.0, "head_trans_rel": 0.0}
    rot, trans = [], []
    for start in (0, 11, 22, 33, 44):
        kf, t, imgs = _keyframes(seq, start)
        a = Emulator(seq, "vggt").predict(imgs, grid, t)
        b = Emulator(seq, "vggt", overrides=no_head).predict(imgs, grid, t)
        assert np.array_equal(a.points_C0, b.points_C0) and np.array_equal(a.conf, b.conf)
        (Ra, pa), (Rb, pb) = camera_poses(a), camera_poses(b)
        assert np.allclose(Ra[0], np.eye(3)) and np.allclose(pa[0], 0.0)  # C0 is the reference
        for i in range(1, 5):
            w = np.linalg.svd(Ra[i] @ Rb[i].T - np.eye(3), compute_uv=False)
            rot.append(np.degrees(np.arcsin(min(1.0, w[0]))))
        depth = np.nanmean(depth_maps(b)) * b.meta["true_scale"]  # the mean scene depth
        trans.append((pa[1:] - pb[1:]) * a.meta["true_scale"] / depth)
    prof = Emulator(seq, "vggt").profile
    # 20 frames x 3 axes: the draws' spread is the profile's within sampling error
    assert np.std(np.concatenate(trans)) == pytest.approx(prof.head_trans_rel, rel=0.35)
    # the angle of a 3-D rotation with per-axis sigma s has mean ~1.6 s
    assert np.mean(rot) == pytest.approx(1.6 * prof.head_rot_deg, rel=0.35)
