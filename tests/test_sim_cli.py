"""ffinit-sim: spec and twin modes write sequences the readers load; bad input is one line
and exit code 2; shipped samples render on demand and re-render when their spec changes."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import SHARED_DATA

from app.cli_sim import main
from ffinit_core.io.asl import read_sequence
from ffinit_core.io.groundtruth import read_groundtruth_csv
from ffinit_core.sim import ensure_rendered, normalize_spec
from ffinit_core.sim.samples import HASH_FILE

ROOT = Path(__file__).resolve().parents[1]
DATA = SHARED_DATA
V102 = DATA / "euroc_gt" / "V1_02_medium.csv"


def test_spec_mode_writes_a_readable_sequence(tmp_path, capsys):
    spec = tmp_path / "s.yaml"
    spec.write_text(yaml.safe_dump({"name": "cli", "scene": "repetitive", "duration_s": 0.5}))
    assert main(["--spec", str(spec), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    seq = read_sequence(tmp_path / "out")
    assert len(seq.frames) == 11 and len(seq.imu) == 101
    assert seq.spec["scene"] == "repetitive"
    assert "mav0" in capsys.readouterr().out


@pytest.mark.shared_data
def test_twin_mode_follows_the_real_euroc_trajectory(tmp_path):
    out = tmp_path / "twin"
    args = ["--twin", str(V102), "--rig", "euroc", "--scene", "room", "--start", "20"]
    assert main(args + ["--duration", "0.5", "--seed", "3", "--out", str(out), "--quiet"]) == 0
    seq = read_sequence(out)
    assert seq.dataset == "euroc" and seq.calib.camera.width == 752
    real = read_groundtruth_csv(V102)
    # Twins keep the real clock: the synthetic ground truth is the real one at the same times.
    p_real = real.position(seq.gt.t_ns)
    assert np.median(np.linalg.norm(seq.gt.p_G_I - p_real, axis=1)) < 3e-3
    assert seq.gt.t_ns[0] - real.t_ns[0] == pytest.approx(20e9, abs=5e6)


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--spec", "missing.yaml"], "missing.yaml"),
        (["--twin", "missing.csv"], "missing.csv"),
        pytest.param(
            ["--twin", str(V102), "--start", "1000"], "covering", marks=pytest.mark.shared_data
        ),  # fmt: skip
        (["--twin", str(V102), "--duration", "0.1"], "duration_s"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, needle):
    assert main(argv + ["--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "\n" not in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_bad_spec_value_and_foreign_out_dir_exit_2(tmp_path, capsys):
    spec = tmp_path / "s.yaml"
    spec.write_text("scene: jungle\n")
    assert main(["--spec", str(spec), "--out", str(tmp_path / "o")]) == 2
    assert "scene" in capsys.readouterr().err
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    spec.write_text("duration_s: 0.5\n")
    assert main(["--spec", str(spec), "--out", str(foreign)]) == 2
    assert (foreign / "notes.txt").read_text() == "keep me"


def test_invalid_yaml_names_the_file_and_line(tmp_path, capsys):
    spec = tmp_path / "broken.yaml"
    spec.write_text("name: x\nscene: [room\n")
    assert main(["--spec", str(spec), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "broken.yaml" in err and "line" in err and "YAML" in err


def test_missing_arguments_exit_2():
    assert main(["--spec", "x.yaml"]) == 2  # --out missing
    assert main([]) == 2


def test_console_script_runs(tmp_path):
    exe = shutil.which("ffinit-sim")
    assert exe is not None, "pip install -e . declares ffinit-sim"
    r = subprocess.run(
        [exe, "--spec", str(tmp_path / "no.yaml"), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "no.yaml" in r.stderr


def test_shipped_samples_are_small_specs():
    files = subprocess.run(
        ["git", "ls-files", "sample_data"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    assert sum((ROOT / f).stat().st_size for f in files) <= 50e6
    names = {"room1": 30.0, "lowtex": 12.0, "outdoor": 12.0}
    for name, duration in names.items():
        spec = normalize_spec(
            yaml.safe_load((ROOT / "sample_data" / name / "spec.yaml").read_text())
        )
        assert spec["duration_s"] == duration and spec["rig"] == "tumvi"
        assert "synthetic" in (ROOT / "sample_data" / name / "README.md").read_text()
    assert "CC BY 4.0" in (ROOT / "sample_data" / "room1" / "README.md").read_text()


def test_ensure_rendered_caches_and_rerenders_on_spec_change(tmp_path):
    sample = tmp_path / "mini"
    sample.mkdir()
    (sample / "spec.yaml").write_text("name: mini\nscene: lowtex\nduration_s: 0.5\n")
    out = ensure_rendered(sample, progress=False)
    assert out == sample / "render" and (out / "mav0" / "imu0" / "data.csv").is_file()
    imu = out / "mav0" / "imu0" / "data.csv"
    first = imu.stat().st_mtime_ns
    assert ensure_rendered(sample, progress=False) == out
    assert imu.stat().st_mtime_ns == first  # cached: not rendered again
    before = imu.read_text()
    (sample / "spec.yaml").write_text(
        "name: mini\nscene: lowtex\nduration_s: 0.5\nseeds: {imu: 9}\n"
    )
    ensure_rendered(sample, progress=False)
    assert imu.read_text() != before and (out / HASH_FILE).is_file()
