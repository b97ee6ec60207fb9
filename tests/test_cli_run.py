"""ffinit-run: the --json contract and one-line errors with exit code 2."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from app.cli_run import main

TOP = {
    "seq",
    "t_new",
    "method",
    "model",
    "success",
    "failure",
    "checks",
    "linear",
    "refined",
    "truth",
    "errors",
    "timing_ms",
}
LINEAR = {"scale", "velocity_I0", "gravity_I0", "inlier_ratio", "num_samples", "singular_values"}
REFINED = {
    "scale",
    "scales",
    "velocity_I0",
    "gravity_I0",
    "iterations",
    "converged",
    "mean_residual_px",
    "covariance_diag",
}
ERRORS = {
    f"{q}_{s}" for s in ("linear", "refined") for q in ("gravity_deg", "velocity_mps", "scale_pct")
}
TIMING = {"window", "prediction", "sampling", "linear", "ransac", "refine", "covariance", "total"}


def _run_json(capsys, *args):
    rc = main(["--seq", "room1", *args, "--json"])
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1  # exactly one JSON object
    return rc, json.loads(out[0])


def test_json_contract_on_room1(capsys):
    rc, out = _run_json(capsys, "--t", "12.5")
    assert set(out) == TOP
    assert out["seq"] == "room1" and out["method"] == "ff"
    assert out["model"] == "emulator:vggt"  # the default profile
    assert abs(out["t_new"] - 12.5) <= 0.025  # nearest camera frame at 20 Hz
    assert out["success"] is True and rc == 0 and out["failure"] is None
    checks = out["checks"]
    assert [c["name"] for c in checks][:4] == [
        "obs.window_outside", "obs.too_few_frames", "obs.imu_gap", "obs.low_rotation"
    ]  # fmt: skip
    assert all(c["passed"] and c["status"] == "pass" for c in checks)
    for c in checks:
        assert c["margin"] == pytest.approx(c["measured"] - c["threshold"], abs=1e-12)
    assert {c["name"]: c["option"] for c in checks}["nl.residual"] == "max_reproj_residual"
    lin = out["linear"]
    assert set(lin) == LINEAR
    assert len(lin["velocity_I0"]) == 3 and len(lin["singular_values"]) == 7
    assert abs(np.linalg.norm(lin["gravity_I0"]) - 9.81) < 1e-6
    assert set(out["truth"]) == {"scale", "velocity_I0", "gravity_I0"}
    assert set(out["errors"]) == ERRORS and set(out["timing_ms"]) == TIMING
    # the errors are those of the printed estimate against the printed truth
    g, gt = np.array(lin["gravity_I0"]), np.array(out["truth"]["gravity_I0"])
    ang = np.degrees(np.arccos(g @ gt / np.linalg.norm(g) / np.linalg.norm(gt)))
    assert out["errors"]["gravity_deg_linear"] == pytest.approx(ang, abs=1e-6)
    s, st = lin["scale"], out["truth"]["scale"]
    assert out["errors"]["scale_pct_linear"] == pytest.approx(100 * abs(s - st) / st)
    ref = out["refined"]
    assert ref is not None and set(ref) == REFINED  # a success has a refined estimate
    g = np.array(ref["gravity_I0"])
    ang = np.degrees(np.arccos(g @ gt / np.linalg.norm(g) / np.linalg.norm(gt)))
    assert out["errors"]["gravity_deg_refined"] == pytest.approx(ang, abs=1e-6)
    s = ref["scale"]
    assert out["errors"]["scale_pct_refined"] == pytest.approx(100 * abs(s - st) / st)


def test_failure_is_a_result_with_exit_code_1(capsys):
    rc, out = _run_json(capsys, "--t", "12.5", "--model", "perfect", "--min-rotation", "300")
    assert rc == 1 and out["success"] is False
    assert out["failure"]["reason"] == "obs.low_rotation"
    assert out["failure"]["threshold"] == 300.0 and out["failure"]["measured"] < 300
    status = {c["name"]: c["status"] for c in out["checks"]}
    assert status["obs.low_rotation"] == "fail" and status["nl.residual"] == "not reached"
    failed = [c for c in out["checks"] if c["status"] == "fail"]
    assert failed[0]["margin"] == out["failure"]["measured"] - 300.0


@pytest.mark.parametrize(
    "args, word",
    [
        (["--seq", "no_such_sequence", "--t", "1"], "no_such_sequence"),
        (["--seq", "room1", "--t", "99"], "t=99"),
        (["--seq", "room1", "--t", "-1"], "t=-1"),
        (["--seq", "room1", "--t", "0.2"], "[0.50, 30.00]"),
        (["--seq", "room1", "--t", "5", "--K", "0"], "K=0"),
        (["--seq", "room1", "--t", "5", "--window", "100"], "window"),
        (["--seq", "room1", "--t", "5", "--model", "nope"], "model"),
        (["--seq", "room1", "--t", "abc"], "--t"),
        (["--seq", "room1"], "--t"),
    ],
)
def test_bad_arguments_one_line_exit_2(capsys, args, word):
    with pytest.raises(SystemExit) as exc:
        raise SystemExit(main(args))
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ffinit-run: error:") and word in err[0]


def test_readable_report(capsys):
    rc = main(["--seq", "room1", "--t", "12.5", "--model", "perfect", "--bias", "truth"])
    text = capsys.readouterr().out
    assert rc == 0 and "success" in text.splitlines()
    # perfect points and the true biases: the printed errors against the simulator's truth
    # are small (measured: gravity 0.08 / 0.09 deg, scale 0.94 / 0.76 %)
    for stage in ("linear", "refined"):
        m = re.search(
            rf"errors {stage}: gravity ([0-9.]+) deg\s+velocity ([0-9.]+) m/s\s+scale ([0-9.]+) %",
            text,
        )
        assert m, text
        gravity, velocity, scale = map(float, m.groups())
        assert gravity < 0.3 and velocity < 0.05 and scale < 2.0, (stage, m.group(0))


def test_cache_stores_then_replays_the_same_prediction(capsys, tmp_path):
    args = ("--t", "12.5", "--model", "emulator:perfect", "--cache", str(tmp_path))
    rc1, first = _run_json(capsys, *args)
    assert rc1 == 0 and len(list(tmp_path.glob("*.npz"))) == 1
    rc2, second = _run_json(capsys, *args)
    first.pop("timing_ms"), second.pop("timing_ms")
    assert rc2 == 0 and first == second
    # a real model name replays only: an empty cache is a reported failure, not a crash
    rc3, out = _run_json(capsys, "--t", "12.5", "--model", "vggt", "--cache", str(tmp_path))
    assert rc3 == 1 and out["failure"]["reason"] == "error.DataError"
    assert str(tmp_path) in out["failure"]["message"]
