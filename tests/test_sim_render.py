"""Rendered depth against geometry: closed forms and multi-view consistency.

Depth consistency: points of frame i (its depth PNG + the ground-truth pose) moved into
frame j and projected with the camera model must land on surfaces of matching depth.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ffinit_core.camera import CameraModel
from ffinit_core.sim.render import Renderer
from ffinit_core.sim.rigs import get_rig
from ffinit_core.sim.scene import TEX_SIZE, Box, Scene


def _pose_G_C(seq, t_ns):
    """(R_G_C, p_G_C) from the written ground truth (sampled on the IMU = camera times)."""
    j = int(np.searchsorted(seq.gt.t_ns, t_ns))
    assert seq.gt.t_ns[j] == t_ns
    R_G_I = Rotation.from_quat(seq.gt.q_G_I[j]).as_matrix()
    T = seq.calib.T_I_C
    return R_G_I @ T[:3, :3], seq.gt.p_G_I[j] + R_G_I @ T[:3, 3]


def _bilinear(img, uv):
    u0 = np.floor(uv[:, 0]).astype(int)
    v0 = np.floor(uv[:, 1]).astype(int)
    a, b = uv[:, 0] - u0, uv[:, 1] - v0
    q = [img[v0, u0], img[v0, u0 + 1], img[v0 + 1, u0], img[v0 + 1, u0 + 1]]
    ok = np.all(np.stack(q) > 0, axis=0)
    val = (1 - a) * (1 - b) * q[0] + a * (1 - b) * q[1] + (1 - a) * b * q[2] + a * b * q[3]
    return val, ok


def _depth_consistency(seq, i, j):
    cam = seq.calib.camera
    Di, Dj = seq.frames.load_depth(i), seq.frames.load_depth(j)
    vv, uu = np.nonzero(Di > 0)
    px = np.stack([uu, vv], -1).astype(float)
    rays = cam.unproject_unit(px)
    P_Ci = rays * (Di[vv, uu] / rays[:, 2])[:, None]
    R_i, p_i = _pose_G_C(seq, seq.frames.t_ns[i])
    R_j, p_j = _pose_G_C(seq, seq.frames.t_ns[j])
    P_Cj = (P_Ci @ R_i.T + p_i - p_j) @ R_j  # R_j^T (R_i P + p_i - p_j)
    uv = cam.project(P_Cj)
    inside = (
        np.all(np.isfinite(uv), axis=1)
        & (uv[:, 0] >= 0)
        & (uv[:, 1] >= 0)
        & (uv[:, 0] < cam.width - 1)
        & (uv[:, 1] < cam.height - 1)
        & (P_Cj[:, 2] > 0.05)
    )
    z_seen, ok = _bilinear(Dj, uv[inside])
    err = np.abs(z_seen[ok] - P_Cj[inside, 2][ok])
    return err, ok.size


def test_depth_is_consistent_across_views_tumvi(sim_seq):
    seq = sim_seq()
    for i, j in ((0, 3), (10, 20), (30, 31)):
        err, n = _depth_consistency(seq, i, j)
        assert n > 50_000, "too few points in view: the test would be vacuous"
        assert np.median(err) < 1e-3, f"frames {i}->{j}: median {np.median(err) * 1e3:.3f} mm"
        assert np.percentile(err, 75) < 3e-3


def test_depth_is_consistent_across_views_euroc_radtan(sim_seq):
    seq = sim_seq(rig="euroc", duration_s=1.0, seed=2)
    err, n = _depth_consistency(seq, 0, 6)
    assert n > 50_000
    assert np.median(err) < 1e-3, f"median {np.median(err) * 1e3:.3f} mm"


def _one_room(lo, hi) -> Scene:
    tex = np.zeros((TEX_SIZE, TEX_SIZE), np.float32)
    box = Box(np.array(lo, float), np.array(hi, float), True, 128.0, 0.0, np.zeros(2))
    return Scene("room", [box], tex, [tex[:: 2**k, :: 2**k] for k in range(5)])


def test_depth_of_a_fronto_parallel_wall_is_its_distance():
    """Closed form: a camera at the centre of a box looking along +x sees the +x wall at
    z-depth = distance to the wall for every pixel that hits it (fisheye, radtan, and a
    plain pinhole whose size is not a multiple of the 16 px tiles)."""
    odd = CameraModel("pinhole", 90, 70, np.array([60.0, 60.0, 44.5, 34.5]))  # 2 px tiles
    for cam in (get_rig("tumvi").camera, get_rig("euroc").camera, odd):
        r = Renderer(cam, _one_room([-2.5, -20, -20], [2.5, 20, 20]))
        R_G_C = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # z_C = +x_G
        img, depth = r.render(R_G_C, np.zeros(3))
        # Rays within 60 degrees of the axis hit the +x wall (the others are 20 m away).
        rays = r.rays_C.reshape(cam.height, cam.width, 3)
        near_axis = rays[..., 2] > np.cos(np.radians(60))
        np.testing.assert_allclose(depth[near_axis], 2.5, rtol=1e-5)
        assert np.all(img[near_axis] == round(128.0 * 0.88))  # x faces shade 0.88


def test_outdoor_sky_has_no_depth_and_ground_is_a_plane(sim_seq):
    seq = sim_seq(scene="outdoor", duration_s=1.0, seed=5)
    cam = seq.calib.camera
    # The scene puts the ground 1.5 m below the lowest point of the trajectory (IMU and camera).
    R_all = Rotation.from_quat(seq.gt.q_G_I)
    p_cam = seq.gt.p_G_I + R_all.apply(seq.calib.T_I_C[:3, 3])
    ground_truth_z = min(seq.gt.p_G_I[:, 2].min(), p_cam[:, 2].min()) - 1.5
    n_sky = 0
    for i in (0, 10, 20):
        D = seq.frames.load_depth(i).astype(np.float64)
        img = seq.frames.load_image(i)
        R_G_C, p_G_C = _pose_G_C(seq, seq.frames.t_ns[i])
        v, u = np.mgrid[0 : cam.height, 0 : cam.width]
        rays_C = cam.unproject_unit(np.stack([u.ravel(), v.ravel()], -1).astype(float))
        d_G = rays_C @ R_G_C.T
        up = (d_G[:, 2] > np.sin(np.radians(65))) & (rays_C[:, 2] > 0)
        n_sky += int(up.sum())
        assert np.all(D.ravel()[up] == 0) and np.all(img.ravel()[up] == 235)
        # Above 65 deg no building reaches (tops <= 13.5 m above the camera, >= 7.5 m away).
        # Steeply down (< -50 deg) the ray meets the ground within ~4 m, nearer than any
        # building (>= 6 m away): z-depth = height / sin(-elevation) * ray_z.
        down = (d_G[:, 2] < -np.sin(np.radians(50))) & (rays_C[:, 2] > 0.1)
        assert down.sum() > 1000
        dist = D.ravel()[down] / rays_C[down, 2]
        ground_z = p_G_C[2] + dist * d_G[down, 2]  # height of every hit point
        # Millimetre quantization of z-depth: distance error <= 0.5 mm / ray_z.
        tol = 0.5e-3 / rays_C[down, 2] + 1e-4
        assert np.all(np.abs(ground_z - ground_truth_z) <= tol)
    assert n_sky > 300
