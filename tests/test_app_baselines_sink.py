"""The Rerun sink on real attempts of the baselines (rendered 3 s TUM-VI room, perfect model):
what it logs for their own stages agrees with the stage records and with the geometry
recomputed here (the model-grid pixels of the tracked rays, LC's aligned camera centres)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from app.recording import column, new_stream, read_rrd_bytes
from app.rerun_sink import RerunSink
from app.rerun_stream import IMAGE_SCALE
from ffinit_core.camera import model_grid_for
from ffinit_core.models.base import camera_poses
from ffinit_core.options import InitConfig
from ffinit_core.pipeline import initialize


class Tee:
    """Forwards every stage to the sink and keeps the records."""

    def __init__(self, sink: RerunSink) -> None:
        self.sink, self.records = sink, {}

    def on_stage(self, stage: str, record: Any) -> None:
        self.records[stage] = record
        self.sink.on_stage(stage, record)


@pytest.fixture(scope="module")
def seq(sim_seq):
    return sim_seq()  # the shared 3 s TUM-VI room


def record(seq, method: str):
    rec = new_stream()
    mem = rec.memory_recording()
    sink = RerunSink(rec, sequence=seq, grid=model_grid_for(seq))
    tee = Tee(sink)
    t = seq.t0_ns + int(2.5e9)
    sink.begin_attempt(0, t, {"method": method})
    cfg = InitConfig.for_dataset("tumvi", model="perfect", method=method)
    result = initialize(seq, t, cfg, observers=[tee])
    sink.end_attempt()
    rec.flush()
    return result, tee.records, read_rrd_bytes(mem.drain_as_bytes())


def test_dep_ab_affines_depth_priors_and_tracks_are_logged_as_recorded(seq):
    result, recs, ent = record(seq, "dep_ab")
    assert result.success, result.failure
    for stage, key in (("depth_affine", "linear"), ("depth_affine_refined", "refined")):
        aff = recs[stage]
        bars, shift = (
            np.array(
                column(ent[f"diagnostics/depth_affine/{key}/{p}"], "BarChart:values")[0][0][
                    "buffer"
                ]
            )
            for p in ("scale", "shift")
        )
        assert bars.shape == (5,)
        np.testing.assert_allclose(bars[aff.frame], aff.a)
        np.testing.assert_allclose(shift[aff.frame], aff.b)
        assert np.all(np.isnan(np.delete(bars, aff.frame)))
    pri = recs["depth_priors"]
    priors = "world/keyframes/estimate/kf{i}/image/depth_priors"
    logged = sum(len(column(ent[priors.format(i=i)], "Points2D:positions")[0])
                 for i in np.unique(pri.frame))  # fmt: skip
    assert logged == len(pri) > 20
    # frame tracks on keyframe 2: the model-grid pixels of the tracked rays (K_grid [u, v, 1])
    # in the pixels of the logged image (the display scale)
    grid, tracks = model_grid_for(seq), recs["frame_tracks"]
    col = int(np.searchsorted(tracks.frame_index, result.window.frame_index[2]))
    uv = tracks.uv[:, col][tracks.valid[:, col]]
    kf2_tracks = ent["world/keyframes/estimate/kf2/image/frame_tracks"]
    px = np.array(column(kf2_tracks, "Points2D:positions")[0])
    want = IMAGE_SCALE * (uv * [grid.fx, grid.fy] + [grid.cx, grid.cy])
    np.testing.assert_allclose(px, want, atol=1e-3)


def test_lc_aligned_trajectory_is_the_model_camera_path_at_lc_scale(seq):
    result, recs, ent = record(seq, "lc")
    assert result.success, result.failure
    line = np.array(column(ent["world/aligned_trajectory"], "LineStrips3D:strips")[0][0])
    assert line.shape == (5, 3)
    # the steps between camera centres are the model's, times LC's scale (a rotation apart)
    _, p_C0 = camera_poses(recs["prediction"])
    steps = np.linalg.norm(np.diff(line, axis=0), axis=1)
    model = recs["aligned_trajectory"].scale * np.linalg.norm(np.diff(p_C0, axis=0), axis=1)
    np.testing.assert_allclose(steps, model, rtol=1e-5)
    # camera 0 sits at R_W_I0 p_I_C (origin I0) in W
    R_W_I0 = result.refined.R_G_Ii[0]
    np.testing.assert_allclose(line[0], R_W_I0 @ seq.calib.p_I_C, atol=1e-5)


def test_dongsi_pose_selection_text(seq):
    result, recs, ent = record(seq, "dongsi")
    text = column(ent["diagnostics/pose_selection"], "TextDocument:text")[0][0]
    sel = recs["pose_selection"]
    assert f"{len(sel.t_ns)} poses" in text and f"{len(sel.features)} features" in text
