"""Prediction cache: exact round trip, misses and bad entries are reported, never used."""

from __future__ import annotations

import shutil
import warnings
from dataclasses import dataclass

import numpy as np
import pytest

from ffinit_core.errors import DataError
from ffinit_core.models.base import Prediction
from ffinit_core.models.cache import (
    CachedModel,
    CacheWarning,
    cache_key,
    entry_path,
    list_cache,
    read_entry,
    summarize_cache,
    verify_cache,
)


@dataclass
class Grid:
    """Stand-in for camera.PinholeGrid: only what the cache reads."""

    name: str = "test"
    width: int = 24
    height: int = 18
    fx: float = 20.0
    fy: float = 20.0
    cx: float = 12.0
    cy: float = 9.0

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])


class CountingModel:
    """Deterministic fake model: output depends on images and t_ns; counts its calls."""

    name = "fake"

    def __init__(self) -> None:
        self.calls = 0

    def key(self) -> str:
        return "fake:v1"

    def predict(self, images, camera, t_ns) -> Prediction:
        self.calls += 1
        rng = np.random.default_rng(int(np.sum(t_ns) % 2**32) + int(images.sum()))
        n, h, w = images.shape
        pts = rng.normal(size=(n, h, w, 3)).astype(np.float32)
        conf = rng.uniform(0, 3, size=(n, h, w)).astype(np.float32)
        conf[:, 0, 0] = 0.0
        pts[:, 0, 0] = np.nan  # invalid cell: non-finite allowed where conf = 0
        meta = {"true_scale": 1.2345678901234567, "t_ns": [int(t) for t in t_ns]}
        meta["R_err"] = rng.normal(size=(n, 3))
        return Prediction(pts, conf, self.name, meta)


def _window(seed: int = 0, n: int = 5, t0: int = 1_000_000_000):
    rng = np.random.default_rng(seed)
    images = rng.integers(0, 255, size=(n, 18, 24), dtype=np.uint8)
    t_ns = t0 + np.arange(n, dtype=np.int64) * 125_000_000
    return images, t_ns


def test_round_trip_is_exact_and_skips_the_model(tmp_path):
    inner = CountingModel()
    model = CachedModel(inner, tmp_path, "fake")
    images, t_ns = _window()
    first = model.predict(images, Grid(), t_ns)
    second = model.predict(images, Grid(), t_ns)
    assert inner.calls == 1 and model.hits == 1 and model.misses == 1
    assert np.array_equal(first.points_C0, second.points_C0, equal_nan=True)
    assert np.array_equal(first.conf, second.conf)
    assert second.meta["true_scale"] == first.meta["true_scale"]  # exact float round trip
    assert np.array_equal(second.meta["R_err"], first.meta["R_err"])
    assert second.meta["t_ns"] == [int(t) for t in t_ns]
    # replay without the model gives the same arrays
    replay = CachedModel(None, tmp_path, "fake").predict(images, Grid(), t_ns)
    assert np.array_equal(replay.conf, first.conf)


def test_key_separates_model_grid_times_and_variant(tmp_path):
    _, t_ns = _window()
    base = entry_path(tmp_path, cache_key("fake", Grid(), t_ns))
    assert base != entry_path(tmp_path, cache_key("other", Grid(), t_ns))
    assert base != entry_path(tmp_path, cache_key("fake", Grid(fx=20.5), t_ns))
    assert base != entry_path(tmp_path, cache_key("fake", Grid(width=28), t_ns))
    assert base != entry_path(tmp_path, cache_key("fake", Grid(), t_ns + 1))
    assert base != entry_path(tmp_path, cache_key("fake", Grid(), t_ns, variant="seed=1"))
    assert base == entry_path(tmp_path, cache_key("fake", Grid(), t_ns.copy()))


def test_missing_entry_without_model_names_folder_and_key(tmp_path):
    images, t_ns = _window()
    with pytest.raises(DataError) as err:
        CachedModel(None, tmp_path, "da3").predict(images, Grid(), t_ns)
    text = str(err.value)
    assert str(tmp_path) in text and "da3" in text and str(int(t_ns[0])) in text
    with pytest.raises(DataError):
        CachedModel(None, tmp_path / "nope", "da3")


def test_corrupt_entry_is_reported_and_recomputed(tmp_path):
    inner = CountingModel()
    model = CachedModel(inner, tmp_path, "fake")
    images, t_ns = _window()
    good = model.predict(images, Grid(), t_ns)
    path = model.entry_for(Grid(), t_ns)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])  # truncated file
    assert not read_entry(path).ok
    assert verify_cache(tmp_path)[0][0] == path
    with pytest.raises(DataError) as err:
        CachedModel(None, tmp_path, "fake").predict(images, Grid(), t_ns)
    assert path.name in str(err.value)
    with pytest.warns(CacheWarning, match=path.name):
        again = model.predict(images, Grid(), t_ns)
    assert inner.calls == 2
    assert np.array_equal(again.conf, good.conf)
    assert read_entry(path).ok and verify_cache(tmp_path) == []


def test_entry_of_another_window_under_this_name_is_not_used(tmp_path):
    inner = CountingModel()
    model = CachedModel(inner, tmp_path, "fake")
    images_a, t_a = _window(0, t0=1_000_000_000)
    images_b, t_b = _window(0, t0=2_000_000_000)
    model.predict(images_a, Grid(), t_a)
    shutil.copy(model.entry_for(Grid(), t_a), model.entry_for(Grid(), t_b))
    assert "file name does not match" in verify_cache(tmp_path)[0][1]
    with pytest.warns(CacheWarning, match="key mismatch in t_ns"):
        model.predict(images_b, Grid(), t_b)
    assert inner.calls == 2


def test_other_images_with_the_same_timestamps_are_recomputed(tmp_path):
    inner = CountingModel()
    model = CachedModel(inner, tmp_path, "fake")
    images_a, t_ns = _window(0)
    images_b, _ = _window(1)
    model.predict(images_a, Grid(), t_ns)
    # a few grey levels of preprocessing difference still hit
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model.predict(np.clip(images_a.astype(int) + 3, 0, 255).astype(np.uint8), Grid(), t_ns)
    assert inner.calls == 1
    with pytest.warns(CacheWarning, match="input images differ"):
        model.predict(images_b, Grid(), t_ns)
    assert inner.calls == 2


def test_bad_arrays_are_reported(tmp_path):
    inner = CountingModel()
    model = CachedModel(inner, tmp_path, "fake")
    images, t_ns = _window()
    pred = model.predict(images, Grid(), t_ns)
    path = model.entry_for(Grid(), t_ns)
    from ffinit_core.models.cache import write_entry

    key = cache_key("fake", Grid(), t_ns)
    bad = Prediction(pred.points_C0, -pred.conf, "fake", {})
    write_entry(path, key, bad, images)
    assert "negative" in read_entry(path).problem
    nan_valid = pred.points_C0.copy()
    nan_valid[1, 2, 3, 0] = np.nan  # conf there is > 0
    assert pred.conf[1, 2, 3] > 0
    write_entry(path, key, Prediction(nan_valid, pred.conf, "fake", {}), images)
    assert "non-finite values in cells with conf > 0" in read_entry(path).problem
    nan_conf = pred.conf.copy()
    nan_conf[0, 1, 1] = np.nan
    write_entry(path, key, Prediction(pred.points_C0, nan_conf, "fake", {}), images)
    assert "non-finite" in read_entry(path).problem
    short = Prediction(pred.points_C0[:3], pred.conf[:3], "fake", {})
    write_entry(path, key, short, images)
    assert "shape" in read_entry(path).problem
    assert len(list_cache(tmp_path)) == 1 and "BAD" in summarize_cache(tmp_path)


def test_emulated_entries_are_kept_apart_by_sequence_and_profile(tmp_path, sim_dir, sim_seq):
    """Two synthetic sequences share their keyframe timestamps (both start at the same t0),
    but an emulated prediction is made from each one's truth: their entries must differ.
    A copy of a sequence in another folder finds the same entries; another calibration of
    the profile does not."""
    from ffinit_core.camera import model_grid_for
    from ffinit_core.io.asl import read_sequence
    from ffinit_core.models.emulator import Emulator
    from ffinit_core.models.factory import make_model

    a = sim_seq()
    b = sim_seq(scene="room", duration_s=3.0, imu_noise=False, bias=False, seed=2)
    t_ns = a.frames.t_ns[[0, 3, 6, 9, 12]]
    assert np.array_equal(t_ns, b.frames.t_ns[[0, 3, 6, 9, 12]])
    grid = model_grid_for(a)
    path_a = make_model("emulator:vggt", a, cache_dir=tmp_path).entry_for(grid, t_ns)
    path_b = make_model("emulator:vggt", b, cache_dir=tmp_path).entry_for(grid, t_ns)
    assert path_a != path_b

    copy = shutil.copytree(sim_dir(), tmp_path / "copy")
    same = make_model("emulator:vggt", read_sequence(copy), cache_dir=tmp_path)
    assert same.entry_for(grid, t_ns) == path_a

    other = Emulator(a, "vggt", overrides={"blur_pose_gain": 0.5}).cache_variant()
    assert other != Emulator(a, "vggt").cache_variant()
