"""The continuous feature tracker against the simulator's truth: every tracked observation of
a feature must be where the feature's 3D point (its first observation's pixel back-projected
with the true depth) projects with the true poses; ids, replenishment, the forward-backward
check and the database's pruning behave as documented."""

from __future__ import annotations

import numpy as np
import pytest

from ffinit_core.camera import model_grid_for
from ffinit_core.errors import ConfigError
from ffinit_core.features.tracker import FeatureTracker, TrackDatabase, track_frames
from ffinit_core.options import InitConfig

N_FRAMES = 20


@pytest.fixture(scope="module")
def seq(sim_seq):
    return sim_seq()  # the shared 3 s TUM-VI room (fisheye raw camera)


def _camera_poses(seq, t_ns):
    R_G_I = seq.gt.rotation(t_ns).as_matrix()
    p_G_I = seq.gt.position(t_ns, spline=True)
    R_G_C = R_G_I @ seq.calib.R_I_C
    return R_G_C, p_G_I + R_G_I @ seq.calib.p_I_C


def _reprojection_errors(seq, tracks, camera, depth_of) -> tuple[np.ndarray, np.ndarray]:
    """(|tracked - true| px, frames since the first observation) of every later observation
    (truth: the first pixel back-projected with the true depth, moved with the true poses,
    projected)."""
    R_G_C, p_G_C = _camera_poses(seq, tracks.t_ns)
    valid = tracks.valid
    errs, gaps = [], []
    for k in range(tracks.num_tracks):
        cols = np.flatnonzero(valid[k])
        if cols.size < 2:
            continue
        f0 = cols[0]
        z = depth_of(int(tracks.frame_index[f0]), tracks.pixels[k, f0])
        if not np.isfinite(z) or z <= 0:
            continue
        P_G = R_G_C[f0] @ (z * np.r_[tracks.uv[k, f0], 1.0]) + p_G_C[f0]
        for f in cols[1:]:
            P_C = R_G_C[f].T @ (P_G - p_G_C[f])
            errs.append(np.linalg.norm(camera.project(P_C[None])[0] - tracks.pixels[k, f]))
            gaps.append(f - f0)
    return np.asarray(errs), np.asarray(gaps)


def _raw_depth(seq):
    def depth_of(frame: int, px: np.ndarray) -> float:
        """True z at a sub-pixel position (bilinear in inverse depth); NaN near an edge."""
        d = seq.frames.load_depth(frame).astype(np.float64)
        u0, v0 = int(np.floor(px[0])), int(np.floor(px[1]))
        q = d[v0 : v0 + 2, u0 : u0 + 2]
        if q.shape != (2, 2) or q.min() <= 0 or q.max() > 1.05 * q.min():
            return np.nan
        fu, fv = px[0] - u0, px[1] - v0
        w = np.array([[(1 - fu) * (1 - fv), fu * (1 - fv)], [(1 - fu) * fv, fu * fv]])
        return float(1.0 / np.sum(w / q))

    return depth_of


def test_raw_frame_tracks_follow_the_true_motion(seq):
    idx = np.arange(N_FRAMES)
    tracks = track_frames(seq.frames.load_images(idx), idx, seq.frames.t_ns[idx],
                          seq.calib.camera, InitConfig().tracker)  # fmt: skip
    assert tracks.num_tracks >= 50
    err, gap = _reprojection_errors(seq, tracks, seq.calib.camera, _raw_depth(seq))
    assert err.size > 500
    _check_errors(err, gap)


def _check_errors(err: np.ndarray, gap: np.ndarray) -> None:
    """Measured with the texture fitted to the real EuRoC clip (issue 26; 796 raw / 778 grid
    observations): one frame after the first observation 0.14 / 0.26 px median; over the 20
    frames 0.61 / 1.13 px median, 90 % below 1.4 / 3.2 px (issue 14's finer texture: 0.10 /
    0.14, 0.44 / 0.54, 1.1 / 1.5 px). The growth with the gap is KLT's translation-only patch
    model on this renderer, not the tracker's chaining: OpenCV's LK run directly from the
    first frame to frame 10 was off the truth by as much. A wrong id, a mixed-up pixel
    convention or a lost sub-pixel refinement shows as several pixels one frame after."""
    assert np.median(err[gap == 1]) < 0.35
    assert np.median(err) < 1.5 and np.quantile(err, 0.9) < 4.0


def test_model_grid_tracks_follow_the_true_motion(seq):
    grid, raw = model_grid_for(seq), seq.calib.camera
    idx = np.arange(N_FRAMES)
    images = [grid.remap(img, raw) for img in seq.frames.load_images(idx)]
    opts = InitConfig().replace(tracker_images="grid").tracker
    tracks = track_frames(images, idx, seq.frames.t_ns[idx], grid, opts)
    raw_depth = _raw_depth(seq)

    def depth_of(frame, px):  # the grid pixel's ray, looked up in the raw depth image
        ray = grid.unproject(px[None])[0]
        return raw_depth(frame, raw.project(ray[None])[0]) * ray[2]

    err, gap = _reprojection_errors(seq, tracks, grid, depth_of)
    assert err.size > 300
    _check_errors(err, gap)


def test_ids_are_unique_tracks_contiguous_and_replenished(seq):
    idx = np.arange(N_FRAMES)
    opts = InitConfig().tracker
    tracks = track_frames(seq.frames.load_images(idx), idx, seq.frames.t_ns[idx],
                          seq.calib.camera, opts)  # fmt: skip
    assert np.all(np.diff(tracks.ids) > 0)
    v = tracks.valid
    for k in range(tracks.num_tracks):  # a lost feature never comes back under its id
        cols = np.flatnonzero(v[k])
        assert np.all(np.diff(cols) == 1)
    # features leave the view over 20 frames, the count is topped off: every frame keeps at
    # least max_features - min(20, max_features / 2) observations
    assert v.sum(axis=0).min() >= opts.max_features - min(20, opts.max_features // 2)
    assert tracks.num_tracks > v.sum(axis=0).max()  # new ids were born on the way
    # first frame: one feature per min-distance cell at most
    first = tracks.pixels[v[:, 0], 0]
    cells = {(int(x // opts.min_distance_px), int(y // opts.min_distance_px)) for x, y in first}
    assert len(cells) == len(first)


def test_forward_backward_check_rejects_steps_into_an_unrelated_image(seq):
    # After frame 0 a frame 1.5 s later, shifted by 7 px: none of frame 0's features can be
    # followed there. Without the check LK still "converges" for some (measured 36 of 66 on
    # the fitted texture's large blobs; 21 of 69 before); tracking back from them does not
    # return to where they started (measured 4 kept; 0 before).
    img = seq.frames.load_image(0)
    noise = np.roll(seq.frames.load_image(30), 7, axis=1)
    counts = {}
    for fb in (0.0, 1.0):
        opts = InitConfig().replace(tracker_fb_threshold=fb, tracker_ransac=False).tracker
        tracker = FeatureTracker(opts, seq.calib.camera)
        tracker.feed(img, 0, 0)
        tracker.feed(noise, 1, 50_000_000)
        dense = tracker.database.dense(seq.calib.camera)
        counts[fb] = int(dense.valid[:, 1].sum()) if dense.num_frames > 1 else 0
    assert counts[1.0] <= 0.15 * max(counts[0.0], 1) and counts[0.0] >= 10


def test_pruning_bounds_the_database(seq):
    tracker = FeatureTracker(InitConfig().tracker, seq.calib.camera)
    for i in range(N_FRAMES):
        tracker.feed(seq.frames.load_image(i), i, int(seq.frames.t_ns[i]))
        tracker.database.prune_before(int(seq.frames.t_ns[i]) - 150_000_000)  # keep ~4 frames
    db = tracker.database
    assert db.frame_index.tolist() == list(range(N_FRAMES - 4, N_FRAMES))
    assert db.num_observations <= 4 * 2 * tracker.options.max_features
    fid = int(db.ids[0])
    track = db.feature(fid)
    assert track.frame_index.min() >= N_FRAMES - 4 and track.pixels.shape == (track.t_ns.size, 2)


def test_bad_images_are_a_config_error(seq):
    tracker = FeatureTracker(InitConfig().tracker, seq.calib.camera)
    with pytest.raises(ConfigError, match="grayscale uint8"):
        tracker.feed(np.zeros((10, 10, 3), np.uint8), 0, 0)
    db = TrackDatabase()
    db.add(1, 10, [0], [[1.0, 2.0]])
    with pytest.raises(ValueError, match="time order"):
        db.add(2, 5, [0], [[1.0, 2.0]])
