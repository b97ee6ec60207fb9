"""ffinit-viz on the command line: headless --record --all, and one-line errors (exit 2)."""

from __future__ import annotations

import json
import socket

import numpy as np

from app.cli_viz import main, rerun_urls
from app.recording import column, read_rrd
from ffinit_core.init.window import attempt_times


def test_record_all_one_attempt_per_window(sim_dir, sim_seq, tmp_path, capsys):
    seq_dir = sim_dir(rig="euroc", duration_s=1.0, seed=2)  # shared with other tests' renders
    out = tmp_path / "out.rrd"
    # the EuRoC rig's IMU biases are V1_01's (0.08 rad/s): at zero-bias linearization some
    # 0.5 s windows fail RANSAC (lin.ransac_inliers); with the true biases every one succeeds
    argv = ["--seq", str(seq_dir), "--record", str(out), "--all", "--model", "perfect"]
    assert main([*argv, "--bias", "truth"]) == 0
    seq = sim_seq(rig="euroc", duration_s=1.0, seed=2)
    n = len(attempt_times(seq.frames.t_ns, 0.5))
    assert n == len(seq.frames) - 10  # at 20 Hz the first 10 frames lack a full 0.5 s window
    printed = capsys.readouterr().out.strip().splitlines()
    assert printed[-1].startswith(f"{out}: {n} attempts")
    ent = read_rrd(out)
    params = [json.loads(p[0]) for p in column(ent["diagnostics/params"], "params_json")]
    assert [p["window_index"] for p in params] == list(range(n))
    assert all(p["model"] == "perfect" for p in params)
    attempts = [a for b in ent["diagnostics/params"] for a in b.column("attempt").to_pylist()]
    assert attempts == list(range(n))
    assert len(column(ent["diagnostics/failure"], "TextLog:text")) == n
    # one overview run: its entries under the id of its configuration, with its options
    (config,) = {p.split("/")[1] for p in ent if p.startswith("overview/")}
    options = json.loads(column(ent[f"overview/{config}/params"], "params_json")[0][0])
    assert options["model"] == "perfect" and options["window"] == 0.5
    assert len(column(ent[f"overview/{config}/outcome"], "TextLog:text")) == n
    # the emulated perfect model on a rendered room with a realistic IMU (noise, EuRoC's
    # biases, given as the truth): every window initializes, and its gravity error against
    # the simulator's truth stays small
    outcomes = [t[0] for t in column(ent[f"overview/{config}/outcome"], "TextLog:text")]
    gravity = column(ent[f"overview/{config}/gravity_deg"], "Scalars:scalars")
    errors = np.array([v[0] for v in gravity])
    assert all(o.startswith("success") for o in outcomes), outcomes
    assert len(errors) == n and np.all(np.isfinite(errors))
    assert np.all(errors < 1.0), errors
    assert not [p for p in tmp_path.iterdir() if p.name != "out.rrd"]  # no temp file left


def test_run_short_names_set_the_config_and_start_window_is_separate(sim_dir, sim_seq, tmp_path):
    # ffinit-run's --window (length L) and --grid mean the same in ffinit-viz; the window
    # shown first is --start-window
    seq_dir = sim_dir(rig="euroc", duration_s=1.0, seed=2)
    out = tmp_path / "short.rrd"
    argv = ["--seq", str(seq_dir), "--record", str(out), "--all", "--model", "perfect"]
    assert main([*argv, "--window", "0.7", "--grid", "2", "--start-window", "1"]) == 0
    seq = sim_seq(rig="euroc", duration_s=1.0, seed=2)
    n = len(attempt_times(seq.frames.t_ns, 0.7))
    assert n == len(seq.frames) - 14  # a 0.7 s window needs 14 frames before it at 20 Hz
    params = [json.loads(p[0]) for p in column(read_rrd(out)["diagnostics/params"], "params_json")]
    assert len(params) == n
    assert all(p["window"] == 0.7 and p["grid"] == 2 for p in params)


def test_existing_record_is_refused_without_force(tmp_path, capsys):
    out = tmp_path / "old.rrd"
    out.write_bytes(b"keep me")
    assert main(["--seq", "room1", "--record", str(out), "--all"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(out) in err[0] and "--force" in err[0]
    assert out.read_bytes() == b"keep me"


def test_all_needs_record(capsys):
    assert main(["--seq", "room1", "--all"]) == 2
    assert "--record" in capsys.readouterr().err


def test_port_in_use_names_the_port_and_the_flag(capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert main(["--seq", "room1", "--port", str(port), "--no-rerun"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(port) in err[0] and "--port" in err[0]


def test_bad_parameter_and_bad_sequence_are_one_line(sim_dir, tmp_path, capsys):
    seq_dir = sim_dir(duration_s=2.0)
    assert (
        main(["--seq", str(seq_dir), "--all", "--record", str(tmp_path / "x.rrd"), "--grid-n", "9"])
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "grid" in err[0]
    assert main(["--seq", "/nonexistent/seq", "--all", "--record", str(tmp_path / "y.rrd")]) == 2
    assert "/nonexistent/seq" in capsys.readouterr().err
    assert main(["--K", "many"]) == 2
    assert "--K" in capsys.readouterr().err


def test_rerun_urls_stay_on_the_host():
    grpc, web = rerun_urls("127.0.0.1", 9876, 9090)
    assert grpc == "rerun+http://127.0.0.1:9876/proxy"
    assert web == "http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy"
