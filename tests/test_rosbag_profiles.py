"""Real-dataset profiles: calibration vs images, rig facts, ground truth brought to the IMU."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SHARED_DATA
from scipy.spatial.transform import Rotation

from ffinit_core.errors import DataError
from ffinit_core.io.asl import read_sequence
from ffinit_core.io.dataset_profiles import (
    check_calibration_matches_images,
    check_sequence,
    gt_to_imu,
)
from ffinit_core.types import GroundTruth

DATA = SHARED_DATA
CLIP = DATA / "euroc_v101_static"


@pytest.mark.shared_data
def test_real_euroc_clip_passes_its_profile():
    seq = read_sequence(CLIP)
    assert seq.dataset == "euroc"
    check_calibration_matches_images(seq)
    assert check_sequence(seq) == []  # 752x480 radtan, 20 Hz camera, 200 Hz IMU, ground truth


@pytest.mark.shared_data
def test_calibration_of_another_rig_is_refused_naming_both(tmp_path):
    (tmp_path / "mav0").symlink_to((CLIP / "mav0").resolve())
    camchain = DATA / "calib" / "tumvi_512_camchain-imucam.yaml"
    (tmp_path / "camchain-imucam.yaml").write_text(camchain.read_text())
    # the reader refuses it itself (issue 30): both sizes, the calibration file and an image
    with pytest.raises(DataError) as err:
        read_sequence(tmp_path)
    text = str(err.value)
    first = sorted((tmp_path / "mav0" / "cam0" / "data").glob("*.png"))[0]
    assert "512x512" in text and "752x480" in text and "camchain-imucam.yaml" in text
    assert first.name in text


def _spinning_gt(n: int = 201, w: float = 0.8):
    t = np.arange(n) * 5_000_000  # 200 Hz
    ts = t / 1e9
    R = Rotation.from_rotvec(np.outer(w * ts, [0, 0, 1]))
    p = np.stack([ts, 0.5 * ts, np.zeros(n)], -1)
    v = np.tile([1.0, 0.5, 0.0], (n, 1))
    return GroundTruth(t, p, R.as_quat(), v), R


def test_gt_to_imu_applies_the_known_lever_arm():
    gt, R = _spinning_gt()
    T_M_I = np.eye(4)
    T_M_I[:3, :3] = Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix()
    T_M_I[:3, 3] = [0.2, -0.1, 0.05]
    imu = gt_to_imu(gt, T_M_I)
    assert np.allclose(imu.p_G_I, gt.p_G_I + R.apply(T_M_I[:3, 3]), atol=1e-12)
    R_G_I = Rotation.from_quat(imu.q_G_I).as_matrix()
    assert np.allclose(R_G_I, R.as_matrix() @ T_M_I[:3, :3], atol=1e-12)
    # velocity: derivative of the new positions (central differences inside)
    dp = (imu.p_G_I[2:] - imu.p_G_I[:-2]) / 0.01
    assert np.max(np.abs(imu.v_G_I[1:-1] - dp)) < 2e-3
    # back with the inverse transform
    back = gt_to_imu(imu, np.linalg.inv(T_M_I))
    assert np.allclose(back.p_G_I, gt.p_G_I, atol=1e-12)


@pytest.mark.shared_data
def test_predict_refuses_a_mismatched_calibration_in_one_line(tmp_path, capsys):
    from app import cli_predict

    (tmp_path / "seq" / "mav0").parent.mkdir()
    (tmp_path / "seq" / "mav0").symlink_to((CLIP / "mav0").resolve())
    camchain = DATA / "calib" / "tumvi_512_camchain-imucam.yaml"
    (tmp_path / "seq" / "camchain-imucam.yaml").write_text(camchain.read_text())
    argv = ["--seq", str(tmp_path / "seq"), "--model", "da3", "--out", str(tmp_path / "c")]
    assert cli_predict.main([*argv, "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "512x512" in err and "752x480" in err
