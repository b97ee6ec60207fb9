"""The simulator's output reads back through the one reader, with the real rig calibration."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from test_io_helpers import TUMVI_CAMCHAIN

from ffinit_core.camera import MODEL_GRID_PROFILES, model_grid_for
from ffinit_core.io.asl import read_sequence
from ffinit_core.io.calib import read_camchain
from ffinit_core.types import TUMVI_IMU_NOISE


@pytest.mark.shared_data
def test_simulated_tumvi_sequence_reads_back(sim_dir):
    root = sim_dir()
    seq = read_sequence(root)
    assert seq.synthetic and seq.dataset == "tumvi"
    assert seq.spec == yaml.safe_load((root / "spec.yaml").read_text())
    # The rig the simulator wrote is the real TUM-VI 512 rig of the Kalibr file.
    real = read_camchain(TUMVI_CAMCHAIN)
    assert seq.calib.camera.model == real.camera.model == "equidistant"
    np.testing.assert_allclose(seq.calib.camera.intrinsics, real.camera.intrinsics, rtol=1e-9)
    np.testing.assert_allclose(seq.calib.camera.distortion, real.camera.distortion, rtol=1e-9)
    np.testing.assert_allclose(seq.calib.T_I_C, real.T_I_C, atol=1e-9)
    assert seq.calib.imu_noise == TUMVI_IMU_NOISE
    assert model_grid_for(seq) is MODEL_GRID_PROFILES["tumvi"]
    # 20 Hz frames with depth, 200 Hz IMU, 17-column ground truth with biases.
    n = len(seq.frames)
    assert n == round(seq.spec["duration_s"] * 20) + 1  # both ends included
    assert np.all(np.diff(seq.frames.t_ns) == 50_000_000)
    assert np.all(np.diff(seq.imu.t_ns) == 5_000_000)
    assert seq.frames.depth_paths is not None and len(seq.frames.depth_paths) == n
    # the velocity column is the derivative of the position column (central differences
    # at 200 Hz: measured 2.5e-4 m/s off at speeds up to 2.3 m/s), biases on every row
    gt = seq.gt
    assert len(gt) == len(seq.imu) and np.array_equal(gt.t_ns, seq.imu.t_ns)
    dp = (gt.p_G_I[2:] - gt.p_G_I[:-2]) / 0.01
    assert np.abs(gt.v_G_I[1:-1] - dp).max() < 2e-3 < np.abs(gt.v_G_I).max()
    assert gt.b_g.shape == gt.b_a.shape == (len(gt), 3)
    assert np.all(np.abs(gt.b_g[0]) > 0) and np.all(np.abs(gt.b_a[0]) > 0)  # bias: True
    img, depth = seq.frames.load_image(0), seq.frames.load_depth(0)
    assert img.shape == depth.shape == (512, 512)
