"""KLT tracks against known image motion: a warped texture, a rendered window, a real clip."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from conftest import SHARED_DATA

from ffinit_core.errors import ConfigError
from ffinit_core.features.klt import Tracks, track_klt
from ffinit_core.options import KltOptions

EUROC_CLIP = SHARED_DATA / "euroc_v101_static"


def _texture(h: int, w: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = np.zeros((h, w), np.float32)
    for sigma, amp in ((8.0, 1.0), (3.0, 0.5), (1.2, 0.25)):
        img += amp * cv2.GaussianBlur(rng.standard_normal((h, w)).astype(np.float32), (0, 0), sigma)
    img = (img - img.min()) / np.ptp(img) * 255
    return img.astype(np.uint8)


def _plane_homographies(n: int, K: np.ndarray) -> list[np.ndarray]:
    """H_i mapping keyframe-0 pixels to keyframe i for a fronto-parallel plane 3 m away,
    camera translating ~5 cm and rotating ~2° per keyframe."""
    from scipy.spatial.transform import Rotation

    Hs = []
    normal, d = np.array([0, 0, 1.0]), 3.0
    for i in range(n):
        R = Rotation.from_rotvec(np.radians([0.8, -1.5, 1.0]) * i).as_matrix()
        t = np.array([0.05, -0.02, 0.03]) * i
        Hs.append(K @ (R - np.outer(t, normal) / d) @ np.linalg.inv(K))
    return Hs


def test_tracks_follow_a_known_homography_to_sub_pixel():
    h, w = 392, 518
    K = np.array([[310.0, 0, 259], [0, 310.0, 196], [0, 0, 1]])
    big = _texture(h + 200, w + 200)
    base = big[100 : 100 + h, 100 : 100 + w]  # keyframe 0
    Hs = _plane_homographies(5, K)
    # keyframe i shows keyframe 0's texture moved by H_i (texture outside the view included)
    shift = np.array([[1, 0, 100], [0, 1, 100], [0, 0, 1.0]])
    imgs = [base] + [
        cv2.warpPerspective(big, H @ np.linalg.inv(shift), (w, h), flags=cv2.INTER_CUBIC)
        for H in Hs[1:]
    ]
    tracks = track_klt(np.stack(imgs), KltOptions())
    assert isinstance(tracks, Tracks) and tracks.num_tracks > 100
    assert tracks.valid[:, 0].all()
    errs = []
    for i in range(1, 5):
        v = tracks.valid[:, i]
        p0 = np.c_[tracks.pixels[v, 0], np.ones(v.sum())]
        q = p0 @ Hs[i].T
        errs.append(np.linalg.norm(tracks.pixels[v, i] - q[:, :2] / q[:, 2:], axis=1))
    errs = np.concatenate(errs)
    assert np.mean(errs < 1.0) > 0.95 and np.median(errs) < 0.2
    assert np.all(tracks.lengths >= 3)


def test_forward_backward_check_drops_tracks_into_an_unrelated_image():
    a = _texture(240, 320, seed=1)
    b = _texture(240, 320, seed=2)  # unrelated content: nothing can be followed
    tracks = track_klt(np.stack([a, a, b]), KltOptions(min_track_length=3))
    assert tracks.num_tracks < 0.1 * KltOptions().max_features
    kept = track_klt(np.stack([a, a, b]), KltOptions(min_track_length=2))
    assert kept.num_tracks > 100  # the first step (identical images) is fine for all
    assert np.allclose(kept.pixels[:, 1], kept.pixels[:, 0], atol=0.05)


def test_bad_images_are_refused_with_the_parameter_named():
    with pytest.raises(ConfigError, match="images"):
        track_klt(np.zeros((1, 10, 10), np.uint8), KltOptions())
    with pytest.raises(ConfigError, match="uint8"):
        track_klt(np.zeros((3, 10, 10), np.float32), KltOptions())


def test_tracks_on_a_rendered_window_land_on_the_true_projection(sim_seq):
    seq = sim_seq()
    cam, calib, gt = seq.calib.camera, seq.calib, seq.gt
    frames = np.array([10, 12, 15, 17, 20])  # 0.5 s at 20 Hz
    images = np.stack([seq.frames.load_image(int(k)) for k in frames])
    tracks = track_klt(images, KltOptions())
    assert tracks.num_tracks >= 50
    depth = seq.frames.load_depth(int(frames[0]))
    # True 3D point of every track from keyframe 0's depth (bilinear, only where the 2x2
    # neighbourhood lies on one surface: at a depth edge the truth itself is ambiguous).
    px0 = tracks.pixels[:, 0]
    j, i = np.floor(px0[:, 0]).astype(int), np.floor(px0[:, 1]).astype(int)
    fx, fy = px0[:, 0] - j, px0[:, 1] - i
    d4 = np.stack([depth[i, j], depth[i, j + 1], depth[i + 1, j], depth[i + 1, j + 1]], 1)
    smooth = (d4.min(1) > 0) & (np.ptp(d4, axis=1) < 0.02 * d4.max(1))
    z = (1 - fy) * ((1 - fx) * d4[:, 0] + fx * d4[:, 1]) + fy * (
        (1 - fx) * d4[:, 2] + fx * d4[:, 3]
    )
    assert smooth.mean() > 0.7
    P_C0 = cam.unproject(px0) * z[:, None]

    def T_G_C(k: int):
        t = seq.frames.t_ns[k]
        R_G_I = gt.rotation(t).as_matrix()
        return R_G_I @ calib.R_I_C, R_G_I @ calib.p_I_C + gt.position(t)

    R0, p0 = T_G_C(int(frames[0]))
    P_G = P_C0 @ R0.T + p0
    within, total = 0, 0
    for kf in range(1, 5):
        R, p = T_G_C(int(frames[kf]))
        truth = cam.project((P_G - p) @ R)
        ok = tracks.valid[:, kf] & smooth
        err = np.linalg.norm(tracks.pixels[ok, kf] - truth[ok], axis=1)
        within += int(np.sum(err < 1.0))
        total += int(ok.sum())
    assert total > 100
    print(f"rendered window: {within}/{total} within 1 px")
    assert within / total >= 0.8


@pytest.mark.shared_data
def test_tracks_on_the_real_euroc_clip_stay_put_while_the_drone_stands_still():
    from ffinit_core.io.asl import read_sequence

    seq = read_sequence(EUROC_CLIP)
    idx = np.linspace(0, 10, 5).astype(int)  # 0.5 s of raw 752x480 images
    gt_p = seq.gt.position(seq.frames.t_ns[idx])
    assert np.ptp(gt_p, axis=0).max() < 0.005  # ground truth: the drone does not move
    tracks = track_klt(np.stack([seq.frames.load_image(int(k)) for k in idx]), KltOptions())
    assert tracks.num_tracks >= 100
    full = tracks.valid.all(axis=1)
    motion = np.linalg.norm(tracks.pixels[full] - tracks.pixels[full, :1], axis=2).max(axis=1)
    assert full.mean() > 0.8 and np.mean(motion < 1.0) >= 0.8
