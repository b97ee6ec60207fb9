"""Rerun read-back of real attempts: a valid transform tree, every attempt's checks and
evidence, and the title saying which attempt, window and time the views show.

Truth: the model-grid camera (the Pinholes), rigid poses, the samples' own pixels (the
projection of the drawn 3D samples through the drawn camera must land on the drawn 2D
samples), and the pipeline's result (the checks).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.recording import new_stream, read_rrd_bytes
from app.rerun_sink import RerunSink
from app.rerun_stream import IMAGE_SCALE
from app.worker import run_request
from ffinit_core.camera import model_grid_for
from ffinit_core.session import InitializerSession
from layouts.entities import PLOTS


def rows(batches, name):
    """{attempt: value} of one column; static rows under None."""
    out = {}
    for b in batches:
        if name not in b.schema.names:
            continue
        keys = (
            b.column("attempt").to_pylist() if "attempt" in b.schema.names else [None] * b.num_rows
        )
        out.update(zip(keys, b.column(name).to_pylist(), strict=True))
    return out


@pytest.fixture(scope="module")
def recorded(sim_seq):
    """Attempt 0: a success on window 10; attempt 1: the same window refused by the rotation
    gate; attempt 2: a success with 4 keyframes on window 12 (one camera without a pose; 3
    keyframes fail here at lin, which would hide every estimate frustum)."""
    seq = sim_seq(duration_s=2.0)
    grid = model_grid_for(seq)
    rec = new_stream()
    mem = rec.memory_recording()
    sink = RerunSink(rec, sequence=seq, grid=grid)
    session = InitializerSession(seq, base={"model": "perfect"})
    outs = [
        run_request(session, 10, {}, sink=sink, attempt=0),
        run_request(session, 10, {"min_rotation": 300.0}, sink=sink, attempt=1),
        run_request(session, 12, {"keyframes": 4}, sink=sink, attempt=2),
    ]
    rec.flush()
    return seq, grid, outs, read_rrd_bytes(mem.drain_as_bytes())


def test_keyframes_form_a_valid_transform_tree(recorded):
    seq, grid, outs, ent = recorded
    assert outs[0].result.success and outs[1].result.failure.reason == "obs.low_rotation"
    assert outs[2].result.success
    # no Clear anywhere (a Clear over a Pinhole's entity breaks Rerun's transform tree)
    assert not [p for p, bs in ent.items() for b in bs if any("Clear" in n for n in b.schema.names)]
    for pose in ("estimate", "truth"):
        for i in range(5):
            cam = ent[f"world/keyframes/{pose}/kf{i}"]
            res = rows(cam, "Pinhole:resolution")
            K = rows(cam, "Pinhole:image_from_camera")
            # static, logged once: the model grid at the display scale of the images
            shown = [round(grid.width * IMAGE_SCALE), round(grid.height * IMAGE_SCALE)]
            assert res == {None: [shown]}
            K_col_major = np.array(K[None][0]).reshape(3, 3).T
            S = np.diag([IMAGE_SCALE, IMAGE_SCALE, 1.0])
            np.testing.assert_allclose(K_col_major, S @ grid.K, rtol=1e-6)
            # a pose at every attempt (never emptied), rigid
            mats = rows(cam, "Transform3D:mat3x3")
            assert sorted(mats) == [0, 1, 2]
            for m in mats.values():
                R = np.array(m[0]).reshape(3, 3)
                np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-5)
                assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-5)
            depth = rows(cam, "Pinhole:image_plane_distance")
            visible = {0: True, 1: pose == "truth", 2: i < 4}  # refused: no estimate
            for a, expect in visible.items():
                # the frustum size is logged when it changes: the viewer shows the latest
                latest = depth[max(k for k in depth if k is not None and k <= a)]
                assert (latest[0] > 0.01) == expect, (pose, i, a)
    # images (and their samples) are children of the estimate cameras only
    images = [p for p in ent if p.endswith("/image")]
    assert sorted(images) == [f"world/keyframes/estimate/kf{i}/image" for i in range(5)]
    for p in ent:
        if "/image" in p:
            assert p.startswith("world/keyframes/estimate/kf")


def test_samples_overlay_the_images_through_the_logged_cameras(recorded):
    """The drawn 3D inlier samples, mapped through the drawn camera of their keyframe
    (Transform3D, then the Pinhole), land on the drawn 2D samples of that keyframe."""
    seq, grid, outs, ent = recorded
    pts = np.array(rows(ent["world/points/sampled"], "Points3D:positions")[0])
    cls = np.array(rows(ent["world/points/sampled"], "Points3D:class_ids")[0])
    frames = outs[0].records["samples"].frame
    errors = []
    for i in range(1, 5):
        cam = ent[f"world/keyframes/estimate/kf{i}"]
        R = np.array(rows(cam, "Transform3D:mat3x3")[0][0]).reshape(3, 3).T  # column major
        t = np.array(rows(cam, "Transform3D:translation")[0][0])
        K = np.array(rows(cam, "Pinhole:image_from_camera")[None][0]).reshape(3, 3).T
        px2d = np.array(rows(ent[f"world/keyframes/estimate/kf{i}/image/samples"],
                             "Points2D:positions")[0])  # fmt: skip
        sel = (frames == i) & (cls == 0)
        p_C = (pts[frames == i] - t) @ R  # R_W_C^T (p_W - p_W_C)
        uv = p_C @ K.T
        proj = uv[:, :2] / uv[:, 2:]
        errors.append(np.linalg.norm(proj - px2d, axis=1)[sel[frames == i]])
    err = np.concatenate(errors)
    # perfect point maps: off by the refinement's residual and the regional-vs-mean scale
    assert np.median(err) < 1.0 and np.percentile(err, 95) < 3.0, np.percentile(err, [50, 95])


def test_each_attempt_has_its_checks_evidence_and_title(recorded):
    seq, grid, outs, ent = recorded
    checks = rows(ent["diagnostics/checks"], "checks_json")
    titles = rows(ent["diagnostics/attempt"], "TextDocument:text")
    for k, out in enumerate(outs):
        got = json.loads(checks[k][0])
        want = [c.to_dict() for c in out.result.checks]
        assert got == json.loads(json.dumps(want)), k
        t = (out.t_new_ns - seq.t0_ns) / 1e9
        assert f"attempt {k} · window {out.window_index} · t = {t:.2f} s" in titles[k][0]
    assert "FAILED · obs · obs.low_rotation" in titles[1][0] and "SUCCESS" in titles[0][0]
    failed = [c for c in json.loads(checks[1][0]) if c["status"] == "fail"]
    assert [c["name"] for c in failed] == ["obs.low_rotation"]
    # evidence: every plot of the success, the obs plots of the refused window (its lin, nl
    # and cov plots emptied), each titled with its attempt
    for k, expect in ((0, PLOTS), (1, {"obs": ("rotation", "gyro", "accel", "counts")})):
        for category, names in PLOTS.items():
            for name in names:
                batches = ent[f"diagnostics/evidence/{category}/{name}"]
                labels = rows(batches, "Points2D:labels")[k]
                strips = rows(batches, "LineStrips2D:strips")[k]
                if name in expect.get(category, ()):
                    assert strips and any(f"attempt {k} ·" in t for t in labels), (k, name)
                else:
                    assert not strips and not labels, (k, category, name)
    # the refused window's rotation curve ends at the gate's measured value, under 300°
    rot = rows(ent["diagnostics/evidence/obs/rotation"], "Points2D:labels")[1]
    measured = outs[1].result.failure.measured
    assert any("gate 300" in t for t in rot)
    assert measured == pytest.approx(outs[1].result.excitation.rotation_deg[-1]) and measured < 300
    # a margin series per check: nl.residual's room, in % of its threshold
    margin = rows(ent["diagnostics/margins/nl.residual"], "Scalars:scalars")
    c = next(c for c in outs[0].result.checks if c.name == "nl.residual")
    assert margin[0][0] == pytest.approx(100 * (c.threshold - c.measured) / c.threshold)
