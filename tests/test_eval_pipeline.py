"""The protocol on the real pipeline, on rendered synthetic sequences with known answers.

- perfect predictions, noise-free IMU: the very first attempt of every segment succeeds, so
  SR = 100 % and T_tot = L exactly (shown by running, not assumed), and the VIO started from
  that nearly exact state tracks the rest of each segment to within 2 cm (the paper's SR);
- a static camera (replayed constant pose): no excitation, every attempt fails with
  obs.low_rotation and segments.csv says so.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.cli_eval import main
from ffinit_core.errors import ConfigError
from ffinit_core.eval.report import read_segments
from ffinit_core.eval.runner import run_protocol
from ffinit_core.eval.source import PipelineSource
from ffinit_core.eval.store import read_attempts


def _static_gt(path: Path, seconds: float = 2.0) -> Path:
    """A TUM-VI style mocap file holding one constant pose (the camera never moves)."""
    t0 = 1_500_000_000_000_000_000
    rows = ["#timestamp [ns],p_x,p_y,p_z,q_w,q_x,q_y,q_z"]
    for k in range(int(seconds * 120) + 1):
        rows.append(f"{t0 + k * 8_333_333},1.0,0.5,1.2,1.0,0.0,0.0,0.0")
    path.write_text("\n".join(rows) + "\n")
    return path


@pytest.fixture(scope="module")
def perfect_run(sim_dir, tmp_path_factory):
    seq_dir = sim_dir(imu_noise=False, bias=False)  # 3 s handheld TUM-VI room
    out = tmp_path_factory.mktemp("eval_perfect")
    src = PipelineSource(model="perfect")
    label = src.register(str(seq_dir))
    run = run_protocol(out, [label], ["ff"], src, segment_s=1.5, progress=False, track=True)
    return out, run


def test_perfect_model_initializes_at_the_first_attempt(perfect_run):
    out, run = perfect_run
    assert len(run.segments) == 2  # 3 s in segments of 1.5 s
    for seg in run.segments:
        assert seg.success and seg.attempts == 1
        assert seg.T_tot_s == pytest.approx(0.5, abs=1e-9)  # T_tot = L
        # perfect points and exact IMU: the refined state is nearly exact against the
        # simulator's truth (measured: gravity 0.004-0.007 deg, scale 0.017-0.025 %)
        assert seg.gravity_deg_refined < 0.05
        assert abs(seg.scale_pct_refined) < 0.2
    rows = read_attempts(out / "attempts.csv")
    assert [r.success for r in rows] == [True, True]
    first = rows[0]
    assert first.t_new_s == pytest.approx(0.5, abs=1e-3)  # first frame at start + L
    assert first.time_ms > 0 and "prediction" in first.timing_ms


def test_perfect_run_writes_tum_poses(perfect_run):
    from ffinit_core.io.trajectory import read_tum

    out, run = perfect_run
    label = run.segments[0].seq
    est = out / "trajectories" / label / "ff" / "seg000_est.tum"
    gt = out / "trajectories" / label / "ff" / "seg000_gt.tum"
    t_e, p_e, _ = read_tum(est)
    t_g, p_g, _ = read_tum(gt)
    assert len(t_e) == 5 and np.array_equal(t_e, t_g)  # the 5 keyframes
    # both relative to I0 (their world frames differ by a yaw): the same path length and the
    # same distance of every keyframe from I0, up to the refined scale error (measured 3e-4)
    length = lambda p: float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))  # noqa: E731
    assert length(p_g) > 0.1  # the keyframes do move
    assert length(p_e) == pytest.approx(length(p_g), rel=5e-3)
    np.testing.assert_allclose(
        np.linalg.norm(p_e[1:], axis=1), np.linalg.norm(p_g[1:], axis=1), rtol=5e-3
    )
    assert np.allclose(p_e[0], 0.0, atol=1e-6) and np.allclose(p_g[0], 0.0, atol=1e-6)


def test_perfect_inits_track_to_the_segment_end(perfect_run):
    """The paper's criterion (iii) on noise-free data: the tracker from a nearly exact init
    stays within the issue's 2 cm (measured 0.07 / 0.10 cm over 1 s), and the written TUM
    pair reproduces Traj. ATE without any further alignment (what evo_ape does without -a)."""
    from ffinit_core.io.trajectory import read_tum

    out, run = perfect_run
    for seg in run.segments:
        assert seg.success_tracked and seg.track == "ok"
        assert seg.traj_ate_m < 0.02 and seg.win_ate_m < 1e-3
    rows = read_attempts(out / "attempts.csv")
    assert all(r.track_ms > 0 for r in rows)
    folder = out / "trajectories" / run.segments[0].seq / "ff"
    t_e, p_e, _ = read_tum(folder / "seg000_track_est.tum")
    t_g, p_g, _ = read_tum(folder / "seg000_track_gt.tum")
    assert np.array_equal(t_e, t_g) and len(t_e) == 4 + 20  # 4 window keyframes + 1 s at 20 Hz
    rmse = float(np.sqrt(np.mean(np.sum((p_e - p_g) ** 2, axis=1))))
    assert rmse == pytest.approx(run.segments[0].traj_ate_m, rel=1e-3, abs=1e-6)


@pytest.fixture(scope="module")
def static_seq(sim_dir, tmp_path_factory):
    """1.2 s of a camera that never moves (every attempt fails: every attempt time is tried)."""
    gt = _static_gt(tmp_path_factory.mktemp("static_gt") / "static.csv")
    return sim_dir(
        duration_s=1.2,
        imu_noise=False,
        bias=False,
        trajectory={"type": "replay", "gt_file": str(gt), "start_s": 0.0},
    )


def test_static_segment_fails_for_lack_of_rotation(static_seq, tmp_path_factory, capsys):
    seq_dir = static_seq
    out = tmp_path_factory.mktemp("eval_static")
    argv = ["--seq", str(seq_dir), "--methods", "ff,dongsi", "--model", "perfect",
            "--segment", "1.2", "--out", str(out), "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    segs = read_segments(out / "segments.csv")
    assert [s.method for s in segs] == ["ff", "dongsi"]
    for s in segs:
        assert not s.success and s.T_tot_s is None
        assert s.attempts == s.frames == 14  # every frame from 0.5 s to 1.15 s tried
        assert s.fail_obs == s.attempts and s.fail_lin == s.fail_nl == s.fail_cov == 0
        assert s.fail_reasons == f"obs.low_rotation:{s.attempts}"
    summary = (out / "summary.md").read_text()
    assert "| Ours (FF) | 1 | 0.0 |" in summary and "| Dong-Si | 1 | 0.0 |" in summary
    for name in ("failure_sources.png", "t_tot.png", "errors.png", "runtime.png"):
        assert (out / "figures" / name).stat().st_size > 1000


def test_a_frame_stride_attempts_at_every_nth_camera_frame_only(static_seq, tmp_path):
    """frame_stride=3 on the static sequence: its attempts are those of the unstrided run
    that fall on every 3rd camera frame of the sequence (read from its mav0), and run.json
    records the stride (the unstrided run's does not); a stride of 0 is a ConfigError."""
    import json

    from ffinit_core.io.catalog import load_sequence

    frames = np.asarray(load_sequence(static_seq).frames.t_ns, dtype=np.int64)
    times = {}
    for name, stride in (("every", None), ("strided", 3)):
        src = PipelineSource(model="perfect", frame_stride=stride)
        label = src.register(str(static_seq))
        run = run_protocol(tmp_path / name, [label], ["ff"], src, segment_s=1.2, progress=False)
        times[name] = [r.t_new_ns for r in run.attempts]
    every_third = set(frames[::3].tolist())
    assert len(times["every"]) == 14  # every frame from 0.5 s to 1.15 s
    assert times["strided"] == [t for t in times["every"] if t in every_third]
    assert len(times["strided"]) in (4, 5)
    assert json.loads((tmp_path / "strided" / "run.json").read_text())["attempt_every"] == 3
    assert "attempt_every" not in json.loads((tmp_path / "every" / "run.json").read_text())
    with pytest.raises(ConfigError, match="frame_stride"):
        PipelineSource(frame_stride=0)


def test_rrd_holds_every_attempt(sim_dir, tmp_path):
    import json

    from app.recording import column, read_rrd

    seq_dir = sim_dir(imu_noise=False, bias=False)
    out = tmp_path / "rec"
    argv = ["--seq", str(seq_dir), "--methods", "ff", "--model", "perfect", "--segment", "1.5",
            "--out", str(out), "--rrd", "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    ent = read_rrd(out / "attempts.rrd")
    params = [json.loads(p[0]) for p in column(ent["diagnostics/params"], "params_json")]
    assert [p["method"] for p in params] == ["ff", "ff"]  # the two attempts of the run
    # one configuration: its overview entity is overview/<config id>/success (app.overview)
    (success,) = [k for k in ent if k.startswith("overview/") and k.endswith("/success")]
    assert len(column(ent[success], "Scalars:scalars")) == 2


def test_sweep_writes_one_table_and_plot_per_parameter(sim_dir, tmp_path):
    import cv2

    seq_dir = sim_dir(imu_noise=False, bias=False)
    out = tmp_path / "sweep"
    argv = ["--seq", str(seq_dir), "--methods", "ff", "--model", "perfect", "--segment", "1.5",
            "--out", str(out), "--sweep", "grid=1,3", "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    table = (out / "sweep_grid.md").read_text().splitlines()
    rows = [ln.split("|") for ln in table if ln.startswith("| 1 ") or ln.startswith("| 3 ")]
    # grid, SR_init, SR (the paper's: tracked to each segment's end), T_tot mean
    assert [tuple(r[i].strip() for i in (1, 3, 4, 5)) for r in rows] == [
        ("1", "100.0", "100.0", "0.50"), ("3", "100.0", "100.0", "0.50")
    ]  # fmt: skip
    img = cv2.imread(str(out / "sweep_grid.png"))
    assert img is not None and img.std() > 5.0
    for v in (1, 3):
        recs = read_attempts(out / "sweep_grid" / f"grid={v}" / "attempts.csv")
        assert {r.sweep for r in recs} == {f"grid={v}"} and all(r.success for r in recs)
