"""The attempt's scene: one object, thinned for viser exactly as if computed at its stride."""

from __future__ import annotations

import numpy as np
import viser

from app.scene import attempt_scene
from app.viser_panel import VizPanel
from ffinit_core.session import InitializerSession

try:  # pytest's rootdir or the tests folder on sys.path
    from tests.test_app_fakes import fake_attempt, fake_initialize, fake_sequence
except ImportError:  # pragma: no cover
    from test_app_fakes import fake_attempt, fake_initialize, fake_sequence


def scene_at(stride: int):
    records = dict(fake_attempt(n_kf=4))
    calib = fake_sequence().calib
    return attempt_scene(records["result"], records, calib.R_I_C, calib.p_I_C, stride=stride)


def test_points_every_16_of_a_stride_8_scene_are_the_stride_16_scene():
    fine, coarse = scene_at(8), scene_at(16)
    points, frame = fine.points_all_every(16)
    # 48 x 64 maps: rows 0, 16, 32 and columns 0, 16, 32, 48, less the invalid (0, 0) cell
    assert len(points) == len(coarse.points_all) == 4 * (3 * 4 - 1)
    np.testing.assert_array_equal(points, coarse.points_all)
    np.testing.assert_array_equal(frame, coarse.points_all_frame)
    assert np.all(fine.points_all_pixel % 8 == 0)


def test_points_every_rounds_to_a_multiple_of_the_scene_stride():
    scene = scene_at(5)
    points, _ = scene.points_all_every(16)  # k = round(16 / 5) = 3: every 15th pixel
    rows = range(0, 48, 15)
    cols = range(0, 64, 15)
    assert len(points) == 4 * (len(rows) * len(cols) - 1)
    assert len(scene.points_all_every(1)[0]) == len(scene.points_all)


def test_panel_without_sink_builds_and_draws_the_scene_itself():
    seq = fake_sequence()
    session = InitializerSession(seq, initialize=fake_initialize, make_model=lambda *a: None)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    panel = VizPanel(server, session, overview=False, auto_run=False, start={"keyframes": 3})
    try:
        panel.request_run()
        assert panel.wait_idle(20)
        scene = panel.history.scene
        assert scene is not None and scene.n_keyframes == 3
        assert sum("/keyframes/" in n for n in panel._nodes) == 6  # estimate + truth
        drawn = panel._nodes["/attempt/points/all"].points
        assert len(drawn) == len(scene.points_all_every(16)[0]) == 3 * (3 * 4 - 1)
    finally:
        panel.close()
        server.stop()
