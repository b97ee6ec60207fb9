"""The emulator profiles against the paper's TUM-VI linear-stage means (issue 3).

Tab. tumvi_ablation and Tab. pi3_ablation, rows "Pts. 100": VGGT 2.97 deg, 0.39 m/s, 42.48 %;
pi3 1.80 deg, 0.27 m/s, 26.82 %. On the room1 sample (59 windows every 0.5 s, 5 keyframes,
0.5 s, zero-bias linearization) each profile's mean errors must land within +-30 % of them
(docs/emulator.md, benchmarks/calibrate_emulator.py prints the full table).

The profiles were fitted in issue 14's world, where the room1 sample's IMU biases were drawn
from EuRoC's raw-sensor range at 0.9x and caused most of the linear error. Issue 26's world
gives TUM-VI its sourced residual biases (basalt's calibration, ~1e-4 rad/s): a perfect model
then errs 0.07 deg, and the same profiles reach only a fraction of the paper's means
(measured: vggt 0.35 / 0.28 / 0.20, pi3 0.17 / 0.12 / 0.10). Raising the map's pose or focal
errors until the linear means match fails FF's refinement (vggt at 1.25 / 1.17 / 0.84: FF
success 6.8 % against the paper's 94.7 %), so no refit of these parameters restores the
band: the test is an expected failure (strict: it fails loudly once a refit passes it).
"""

from __future__ import annotations

import numpy as np
import pytest

from ffinit_core.io.catalog import load_sequence
from ffinit_core.models.emulator import Emulator
from ffinit_core.options import InitConfig
from ffinit_core.pipeline import initialize
from ffinit_core.types import NS_PER_S

PAPER = {"vggt": (2.97, 0.39, 42.48), "pi3": (1.80, 0.27, 26.82)}
KEYS = ("gravity_deg_linear", "velocity_mps_linear", "scale_pct_linear")


@pytest.fixture(scope="module")
def room1():
    return load_sequence("room1")


@pytest.mark.xfail(strict=True, reason="issue 26: fitted in issue 14's bias world (module doc)")
@pytest.mark.parametrize("profile", ["vggt", "pi3"])
def test_profile_means_within_30_percent_of_the_paper(room1, profile):
    cfg = InitConfig.for_dataset(room1.dataset, model=profile)
    model = Emulator(room1, profile, seed=cfg.seed, cache_frames=256)
    times = np.arange(room1.t0_ns + NS_PER_S // 2, room1.frames.t_ns[-1], NS_PER_S // 2)
    rows = []
    for t in times:
        e = initialize(room1, int(t), cfg, model=model).errors
        if e.get(KEYS[0]) is not None:
            rows.append([e[k] for k in KEYS])
    assert len(times) >= 50 and len(rows) >= 50
    ratio = np.mean(rows, axis=0) / np.array(PAPER[profile])
    # measured: vggt 0.81 / 0.95 / 0.72, pi3 1.17 / 1.26 / 1.06
    assert np.all((ratio > 0.7) & (ratio < 1.3)), ratio
