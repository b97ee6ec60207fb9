"""A K that cannot reach min_samples is refused before the model runs (issue 28): the
capacity sampling.max_samples against what sample_points returns from a prediction that is
confident everywhere, and the refusal of a real attempt without a prediction."""

from __future__ import annotations

import numpy as np
import pytest

from ffinit_core.camera import PinholeGrid
from ffinit_core.init import sampling
from ffinit_core.models.base import Prediction
from ffinit_core.options import InitConfig
from ffinit_core.types import NS_PER_S


@pytest.mark.parametrize("K", [1, 7, 10, 13, 100, 400])
def test_capacity_is_what_a_prediction_confident_everywhere_gives(K):
    N, H, W = 5, 48, 64
    grid = PinholeGrid("test", W, H, 50.0, 50.0, W / 2, H / 2)
    rng = np.random.default_rng(K)
    points = rng.uniform(1.0, 3.0, (N, H, W, 3)).astype(np.float32)
    conf = np.full((N, H, W), 1e3, np.float32)  # above any confidence threshold
    pred = Prediction(points, conf, "test")
    cfg = InitConfig().replace(K=K, min_samples=1)
    got = sampling.sample_points(pred, grid, cfg)
    assert len(got) == sampling.max_samples(H, W, K, N)
    need = len(got) + 1
    fail = sampling.refuse_unreachable(grid, N, cfg.replace(min_samples=need))
    assert fail is not None and fail.reason == "obs.too_few_samples"
    assert fail.measured == len(got) and fail.threshold == need
    assert sampling.refuse_unreachable(grid, N, cfg.replace(min_samples=len(got))) is None


class _CountingModel:
    """A model that must not be asked: counts predict / recall calls."""

    name = "counting"

    def __init__(self):
        self.calls = 0

    def key(self) -> str:
        return "counting"

    def recall(self, camera, t_ns):
        self.calls += 1
        return None

    def predict(self, images, camera, t_ns):
        self.calls += 1
        raise AssertionError("the model ran for an attempt that cannot reach min_samples")


def test_an_attempt_whose_K_cannot_reach_min_samples_is_refused_before_the_prediction():
    from ffinit_core.pipeline import initialize
    from ffinit_core.session import load_sequence

    seq = load_sequence("room1")
    cfg = InitConfig.for_dataset(seq.dataset, method="ff", model="vggt").replace(K=10)
    assert 10 * (cfg.window.keyframes - 1) < cfg.accept.min_samples  # the paper's Pts. 10
    model = _CountingModel()
    res = initialize(seq, seq.t0_ns + int(12.5 * NS_PER_S), cfg, model=model)
    assert not res.success and res.failure.reason == "obs.too_few_samples"
    assert "before the prediction" in res.failure.message
    assert res.failure.measured == 10 * (cfg.window.keyframes - 1)
    assert model.calls == 0
    failed = [c for c in res.checks if c.status == "fail"]
    assert [c.name for c in failed] == ["obs.too_few_samples"]
