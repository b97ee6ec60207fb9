"""The emulator profiles against the paper's TUM-VI linear-stage means (issue 3, refit in 26).

Tab. tumvi_ablation and Tab. pi3_ablation, rows "Pts. 100": VGGT 2.97 deg, 0.39 m/s, 42.48 %;
pi3 1.80 deg, 0.27 m/s, 26.82 %. On the room1 sample (59 windows every 0.5 s, 5 keyframes,
0.5 s, zero-bias linearization) each profile's mean errors must land within +-30 % of them
(docs/emulator.md, benchmarks/calibrate_emulator.py prints the full table).

The profiles' drift_* sizes were fitted to these cells (registry: emulator.drift_*), so this
is a regression check of that fit, not an independent truth; what it guards is that the fit
still holds in the world the sample is rendered in (issue 14's fit stopped holding when issue
26 gave TUM-VI its sourced residual biases). The independent part is the second test: FF's
refinement, which estimates the IMU biases, must absorb the drift (its success is not fitted).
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


_RUNS: dict[str, tuple[np.ndarray, float]] = {}


def _run(room1, profile: str) -> tuple[np.ndarray, float]:
    """(linear means / the paper's, FF success fraction) over the sample's windows."""
    if profile in _RUNS:
        return _RUNS[profile]
    cfg = InitConfig.for_dataset(room1.dataset, model=profile)
    model = Emulator(room1, profile, seed=cfg.seed, cache_frames=256)
    times = np.arange(room1.t0_ns + NS_PER_S // 2, room1.frames.t_ns[-1], NS_PER_S // 2)
    rows, success = [], 0
    for t in times:
        res = initialize(room1, int(t), cfg, model=model)
        success += bool(res.success)
        if res.errors.get(KEYS[0]) is not None:
            rows.append([res.errors[k] for k in KEYS])
    assert len(times) >= 50 and len(rows) >= 50
    _RUNS[profile] = (np.mean(rows, axis=0) / np.array(PAPER[profile]), success / len(times))
    return _RUNS[profile]


@pytest.mark.parametrize("profile", ["vggt", "pi3"])
def test_profile_means_within_30_percent_of_the_paper(room1, profile):
    """Regression check of the drift_* fit (tuned to these cells, see the module doc)."""
    ratio, _ = _run(room1, profile)
    # measured (2026-12-25): vggt 1.00 / 1.11 / 0.84, pi3 1.21 / 1.13 / 0.91
    assert np.all((ratio > 0.7) & (ratio < 1.3)), ratio


@pytest.mark.parametrize("profile", ["vggt", "pi3"])
def test_refinement_absorbs_the_drift(room1, profile):
    """The same windows: FF's refinement (biases estimated) follows the drift and passes its
    checks about as often as the paper's FF (94.7 % vggt, 92.0 % pi3). Not fitted: raising the
    per-frame pose or focal errors to the same linear means gave 6.8 % (docs/emulator.md)."""
    _, success = _run(room1, profile)
    # measured (2026-12-25): vggt 93.2 %, pi3 94.9 %
    assert success >= 0.85, success
