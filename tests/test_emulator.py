"""The point-map emulator against the renderer's truth, its determinism and its profiles."""

from __future__ import annotations

import numpy as np
import pytest

from ffinit_core.errors import ConfigError
from ffinit_core.models.emulator import Emulator
from ffinit_core.models.factory import EMULATOR_PROFILES, make_model
from ffinit_core.models.profiles import PROFILES, resolve_profile


@pytest.fixture(scope="module")
def seq(sim_seq):
    return sim_seq(duration_s=2.0)  # shared with other tests' renders


@pytest.fixture(scope="module")
def window(seq):
    from ffinit_core.camera import model_grid_for
    from ffinit_core.init.window import select_window
    from ffinit_core.options import InitConfig

    win = select_window(seq, seq.t0_ns + 1_200_000_000, InitConfig())
    return win, model_grid_for(seq)


def _metric_in_frame(pred, seq, t_ns, i, j):
    """Points of keyframe i (metric, via true_scale) expressed in keyframe j's camera."""
    R_G_I = seq.gt.rotation(t_ns).as_matrix()
    p_G_I = seq.gt.position(t_ns)
    R_G_C = R_G_I @ seq.calib.R_I_C
    p_G_C = p_G_I + R_G_I @ seq.calib.p_I_C
    valid = pred.conf[i] > 0
    P_C0 = pred.points_C0[i][valid].astype(float) * pred.meta["true_scale"]
    P_G = P_C0 @ R_G_C[0].T + p_G_C[0]
    return (P_G - p_G_C[j]) @ R_G_C[j], valid


def test_perfect_points_agree_with_the_true_depth_of_other_frames(seq, window):
    win, grid = window
    pred = Emulator(seq, "perfect").predict(win.images, grid, win.t_ns)
    # frame 0 depth map of the same emulator, compared with frame 3's points seen from C0
    P, _ = _metric_in_frame(pred, seq, win.t_ns, 3, 0)
    uv = grid.project(P)
    ui = np.round(uv).astype(int)
    on_px = np.all(np.abs(uv - ui) < 0.05, axis=1)
    inside = (ui[:, 0] >= 0) & (ui[:, 0] < grid.width) & (ui[:, 1] >= 0) & (ui[:, 1] < grid.height)
    sel = on_px & inside & (P[:, 2] > 0)
    z0 = pred.points_C0[0][..., 2].astype(float) * pred.meta["true_scale"]
    c0 = pred.conf[0]
    ok = sel.copy()
    ok[sel] = c0[ui[sel, 1], ui[sel, 0]] > 0
    dz = z0[ui[ok, 1], ui[ok, 0]] - P[ok, 2]
    assert ok.sum() > 200
    # millimetre PNG depth: agreement to ~1 mm (occlusions make a few large differences)
    assert np.median(np.abs(dz)) < 1e-3
    # and every frame's points lie on their own pixel rays (normalised by the mean distance)
    P3, valid = _metric_in_frame(pred, seq, win.t_ns, 3, 3)
    v, u = np.nonzero(valid)
    rays = grid.unproject(np.column_stack([u, v]).astype(float))
    np.testing.assert_allclose(P3[:, :2] / P3[:, 2:3], rays[:, :2], atol=1e-4)
    d = np.linalg.norm(pred.points_C0[pred.conf > 0], axis=1)
    assert d.mean() == pytest.approx(1.0, rel=1e-4)


def test_emulator_is_deterministic_and_seeded(seq, window):
    win, grid = window
    a = Emulator(seq, "vggt", seed=3).predict(win.images, grid, win.t_ns)
    b = Emulator(seq, "vggt", seed=3).predict(win.images, grid, win.t_ns)
    c = Emulator(seq, "vggt", seed=4).predict(win.images, grid, win.t_ns)
    np.testing.assert_array_equal(a.points_C0, b.points_C0)
    np.testing.assert_array_equal(a.conf, b.conf)
    assert a.meta == b.meta
    assert not np.array_equal(a.points_C0, c.points_C0)
    # another window (other timestamps) draws other errors with the same seed
    d = Emulator(seq, "vggt", seed=3).predict(win.images, grid, win.t_ns + 50_000_000)
    assert not np.array_equal(a.points_C0[1:], d.points_C0[1:])


def test_vggt_confidence_and_errors(seq, window):
    win, grid = window
    perfect = Emulator(seq, "perfect").predict(win.images, grid, win.t_ns)
    vggt = Emulator(seq, "vggt").predict(win.images, grid, win.t_ns)
    assert vggt.points_C0.dtype == np.float32 and vggt.conf.dtype == np.float32
    valid = vggt.conf > 0
    assert np.all(vggt.conf[valid] >= 1.0) and np.all(vggt.points_C0[~valid] == 0)
    # vggt keeps the edge cells perfect drops (flying pixels), with lower confidence
    assert valid.sum() > (perfect.conf > 0).sum()
    # its points differ from the truth: pose/focal errors move frame 3 off its true place
    both = valid[3] & (perfect.conf[3] > 0)
    p = perfect.points_C0[3][both] * perfect.meta["true_scale"]
    q = vggt.points_C0[3][both] * vggt.meta["true_scale"]
    rel = np.linalg.norm(p - q, axis=1) / np.linalg.norm(p, axis=1)
    assert 1e-3 < np.median(rel) < 0.1


def test_textureless_cells_get_lower_confidence(seq, window):
    win, grid = window
    img = win.images.copy()
    img[:, :, : grid.width // 2] = 128  # left half flat
    pred = Emulator(seq, "vggt").predict(img, grid, win.t_ns)
    left = pred.conf[:, :, 20 : grid.width // 2 - 20]
    right = pred.conf[:, :, grid.width // 2 + 20 : -20]
    assert np.median(left[left > 0]) < 1.1 <= np.median(right[right > 0])


def test_sky_gets_finite_depth_and_low_confidence(sim_seq):
    from ffinit_core.camera import model_grid_for

    out = sim_seq(scene="outdoor", duration_s=1.0, seed=5)
    grid = model_grid_for(out)
    t = out.frames.t_ns[[0, 5, 10]]
    emu = Emulator(out, "vggt")
    pred = emu.predict(None, grid, t)
    sky = emu._true_frame(int(t[0]), grid).sky
    assert sky.mean() > 0.05  # the outdoor scene shows sky
    assert np.all(np.isfinite(pred.points_C0[0][sky]))
    assert np.all(pred.points_C0[0][sky][:, 2] > 0)
    # vggt lets a fraction of the sky pass any threshold (the open-sky failure, counted in
    # test_sim_world); with that rate at 0 all of it stays below the 1.1 threshold
    reliable = Emulator(out, "vggt", overrides={"sky_pass_rate": 0.0}).predict(None, grid, t)
    assert np.all((reliable.conf[0][sky] >= 1.0) & (reliable.conf[0][sky] < 1.1))
    passing = np.mean(pred.conf[0][sky] >= 1.1)
    assert passing == pytest.approx(PROFILES["vggt"].sky_pass_rate, abs=1e-3)
    perfect = Emulator(out, "perfect").predict(None, grid, t)
    assert np.all(perfect.conf[0][sky] == 0)


def test_profiles_overrides_and_factory(seq, tmp_path):
    assert set(EMULATOR_PROFILES) == {"perfect", "vggt", "pi3"}
    p = resolve_profile("vggt", {"pose_rot_deg": 2.0})
    assert p.pose_rot_deg == 2.0 and p.focal_err == PROFILES["vggt"].focal_err
    yml = tmp_path / "prof.yaml"
    yml.write_text("depth_noise: 0.05\n")
    assert resolve_profile("emulator:pi3", yml).depth_noise == 0.05
    with pytest.raises(ConfigError, match="emulator.bogus"):
        resolve_profile("vggt", {"bogus": 1})
    with pytest.raises(ConfigError, match="model"):
        resolve_profile("nope")
    with pytest.raises(ConfigError, match="model"):
        make_model("nope", seq)
    m = make_model("pi3", seq, seed=2)
    assert m.name == "emulator:pi3" and m.seed == 2
    assert make_model("emulator:perfect", seq).profile.name == "perfect"
    assert m.key() != make_model("pi3", seq, seed=3).key()
