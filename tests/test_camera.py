"""Camera models and the model grid: geometry against closed forms and OpenCV."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from ffinit_core.camera import (
    MODEL_GRID_PROFILES,
    CameraModel,
    PinholeGrid,
    derive_model_grid,
    model_grid_for,
)
from ffinit_core.errors import ConfigError
from ffinit_core.types import (
    TUMVI_IMU_NOISE,
    Calibration,
    CameraFrames,
    ImuData,
    Sequence,
)

EUROC_CAM0 = CameraModel(
    "pinhole-radtan",
    752,
    480,
    [458.654, 457.296, 367.215, 248.375],
    [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05],
)
TUMVI_512 = CameraModel(
    "equidistant",
    512,
    512,
    [190.97847715128717, 190.9733070521226, 254.93170605935475, 256.8974428996504],
    [0.0034823894022493434, 0.0007150348452162257, -0.0020532361418706202, 0.00020293673591811182],
)
TUMVI_1024 = CameraModel(
    "equidistant",
    1024,
    1024,
    [380.81042871360756, 380.81194179427075, 510.29465304840727, 514.3304630538506],
    [0.010171079892421483, -0.010816440029919381, 0.005942781769412756, -0.001662284667857643],
)


def all_pixels(cam) -> np.ndarray:
    v, u = np.mgrid[0 : cam.height, 0 : cam.width]
    return np.stack([u.ravel(), v.ravel()], axis=-1).astype(np.float64)


def test_profiles_have_the_pinned_numbers():
    eu, tv = MODEL_GRID_PROFILES["euroc"], MODEL_GRID_PROFILES["tumvi"]
    assert (eu.width, eu.height) == (518, 280)
    assert (eu.fx, eu.fy, eu.cx, eu.cy) == (257.221205544979, 255.511586380005, 259, 140)
    assert (tv.width, tv.height) == (518, 392)
    assert (tv.fx, tv.fy, tv.cx, tv.cy) == (309.816217031999, 309.817448030133, 259, 196)
    np.testing.assert_array_equal(tv.K, [[tv.fx, 0, 259], [0, tv.fy, 196], [0, 0, 1]])
    assert "518x392" in tv.describe() and "309.816217031999" in tv.describe()


@pytest.mark.parametrize("cam", [EUROC_CAM0, TUMVI_512], ids=["radtan", "equidistant"])
def test_round_trip_whole_image(cam):
    px = all_pixels(cam)
    bearings = cam.unproject_unit(px)
    assert np.all(np.isfinite(bearings))
    np.testing.assert_allclose(np.linalg.norm(bearings, axis=1), 1.0, atol=1e-12)
    assert np.abs(cam.project(bearings) - px).max() < 1e-6
    rays = cam.unproject(px)  # z = 1 rays: all pixels for radtan, < 90 degrees for fisheye
    ok = np.isfinite(rays[:, 0])
    assert np.all(rays[ok, 2] == 1.0)
    assert np.abs(cam.project(rays[ok]) - px[ok]).max() < 1e-6
    if cam.model == "pinhole-radtan":
        assert ok.all()
    else:  # the TUM-VI lens sees beyond 90 degrees in its corners
        assert 0.85 < ok.mean() < 1.0
        assert np.all(bearings[~ok, 2] <= 1e-12)


def test_round_trip_tumvi_1024_inside_image_circle():
    """The 1024 model's polynomial folds at 107 degrees: the far corners have no preimage
    (they are outside the lens' image circle) and are reported as NaN, the rest round-trips."""
    px = all_pixels(TUMVI_1024)
    bearings = TUMVI_1024.unproject_unit(px)
    ok = np.isfinite(bearings[:, 0])
    assert 0.95 < ok.mean() < 1.0
    assert np.abs(TUMVI_1024.project(bearings[ok]) - px[ok]).max() < 1e-6
    r = np.hypot(*(px[~ok] - TUMVI_1024.intrinsics[2:]).T)
    assert r.min() > 600  # only corner pixels, far outside the 512 px radius circle


def test_projection_matches_opencv():
    rng = np.random.default_rng(1)
    P = rng.normal(size=(500, 3))
    P[:, 2] = np.abs(P[:, 2]) + 0.3
    ref, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), EUROC_CAM0.K, EUROC_CAM0.distortion)
    assert np.abs(EUROC_CAM0.project(P) - ref.reshape(-1, 2)).max() < 1e-8
    K, D = TUMVI_512.K, TUMVI_512.distortion
    ref, _ = cv2.fisheye.projectPoints(P.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
    assert np.abs(TUMVI_512.project(P) - ref.reshape(-1, 2)).max() < 1e-8


def test_unprojection_matches_opencv_near_centre():
    px = np.array([[300.0, 200.0], [400.0, 260.0], [367.0, 248.0], [250.0, 150.0]])
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)
    ref = cv2.undistortPoints(
        px.reshape(-1, 1, 2), EUROC_CAM0.K, EUROC_CAM0.distortion, criteria=crit
    ).reshape(-1, 2)
    np.testing.assert_allclose(EUROC_CAM0.unproject(px)[:, :2], ref, atol=1e-9)
    ref = cv2.fisheye.undistortPoints(
        px.reshape(-1, 1, 2), TUMVI_512.K, TUMVI_512.distortion, criteria=crit
    ).reshape(-1, 2)
    np.testing.assert_allclose(TUMVI_512.unproject(px)[:, :2], ref, atol=1e-9)


def test_pinhole_grid_project_unproject_closed_form():
    g = MODEL_GRID_PROFILES["euroc"]
    P = np.array([[0.2, -0.1, 2.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    uv = g.project(P)
    np.testing.assert_allclose(uv[0], [259 + g.fx * 0.1, 140 - g.fy * 0.05])
    np.testing.assert_allclose(uv[1], [259, 140])
    assert np.all(np.isnan(uv[2]))
    np.testing.assert_allclose(g.unproject(uv[:2]), P[:2] / P[:2, 2:3])


CASES = [
    (EUROC_CAM0, MODEL_GRID_PROFILES["euroc"]),
    (TUMVI_512, MODEL_GRID_PROFILES["tumvi"]),
    (TUMVI_1024, MODEL_GRID_PROFILES["tumvi"]),
]


@pytest.mark.parametrize("raw,grid", CASES, ids=["euroc", "tumvi512", "tumvi1024"])
def test_remap_samples_where_the_raw_model_projects(raw, grid):
    """Remap images whose values are their own raw pixel coordinates: the grid then holds
    where it sampled, which must be the raw projection of the grid pixel's ray."""
    v, u = np.mgrid[0 : raw.height, 0 : raw.width].astype(np.float32)
    sampled = np.stack([grid.remap(u, raw), grid.remap(v, raw)], axis=-1)
    valid = grid.valid_mask(raw)
    assert valid.mean() > 0.99
    rays = grid.unproject(grid.pixel_grid())
    truth = raw.project(rays).reshape(grid.height, grid.width, 2)
    err = np.linalg.norm(sampled - truth, axis=-1)[valid]
    assert err.max() < 0.05

    # The reverse direction, independent of how the maps were built: a raw pixel, seen
    # through the grid camera, is found again in the remapped coordinate images.
    rng = np.random.default_rng(0)
    px = rng.uniform([0, 0], [raw.width - 1, raw.height - 1], size=(2000, 2))
    q = grid.project(raw.unproject_unit(px))
    inside = (
        np.isfinite(q[:, 0])
        & (q[:, 0] >= 0)
        & (q[:, 1] >= 0)
        & (q[:, 0] <= grid.width - 1)
        & (q[:, 1] <= grid.height - 1)
    )
    assert inside.sum() > 200
    qx = q[inside, 0].astype(np.float32).reshape(-1, 1)
    qy = q[inside, 1].astype(np.float32).reshape(-1, 1)
    back = np.stack(
        [cv2.remap(sampled[..., k], qx, qy, cv2.INTER_LINEAR)[:, 0] for k in range(2)], -1
    )
    assert np.abs(back - px[inside]).max() < 0.05


def test_remap_analytic_image():
    """A smooth function of raw pixel coordinates, remapped, equals the function at the
    raw projections (bilinear error of this function is below 1e-3)."""
    raw, grid = EUROC_CAM0, MODEL_GRID_PROFILES["euroc"]

    def f(u, v):
        return np.sin(u / 23.0) * np.cos(v / 17.0) + u / 500.0

    v, u = np.mgrid[0 : raw.height, 0 : raw.width]
    img = f(u, v).astype(np.float32)
    out = grid.remap(img, raw)
    truth = raw.project(grid.unproject(grid.pixel_grid()))
    expect = f(truth[:, 0], truth[:, 1]).reshape(grid.height, grid.width)
    assert np.abs(out - expect)[grid.valid_mask(raw)].max() < 1.5e-3
    # A half-pixel convention error would show at ~30x that level.
    shifted = f(truth[:, 0] + 0.5, truth[:, 1]).reshape(grid.height, grid.width)
    assert np.abs(out - shifted).max() > 1e-2


def test_remap_maps_are_cached_per_camera():
    grid = PinholeGrid("t", 518, 392, 300.0, 300.0, 259.0, 196.0)
    a = grid.remap_maps(TUMVI_512)
    assert grid.remap_maps(TUMVI_512) is a
    assert grid.remap_maps(TUMVI_1024) is not a
    assert a[0].dtype == np.float32 and a[0].shape == (392, 518)


def test_derive_model_grid_euroc_close_to_pinned():
    """The recipe on EuRoC cam0 gives the pinned size and K within 0.3 % (OpenCV's optimal
    new camera matrix is approximate and version-dependent)."""
    g = derive_model_grid(EUROC_CAM0)
    pinned = MODEL_GRID_PROFILES["euroc"]
    assert (g.width, g.height) == (pinned.width, pinned.height)
    assert (g.cx, g.cy) == (259.0, 140.0)
    np.testing.assert_allclose([g.fx, g.fy], [pinned.fx, pinned.fy], rtol=3e-3)
    assert g.valid_mask(EUROC_CAM0).all()  # alpha 0 + zoom 1.05: no black border


def test_derive_model_grid_fisheye_size_and_validity():
    for raw in (TUMVI_512, TUMVI_1024):
        g = derive_model_grid(raw)
        assert (g.width, g.height) == (518, 392)  # 4:3 crop, height a multiple of 14
        assert (g.cx, g.cy) == (259.0, 196.0)
        assert g.valid_mask(raw).all()
        assert "518x392" in str(g)


def test_derive_model_grid_plain_pinhole():
    raw = CameraModel("pinhole", 640, 480, [500.0, 500.0, 320.0, 240.0])
    g = derive_model_grid(raw)
    s = 518 / 640
    assert (g.width, g.height) == (518, 392)  # 480 * s = 388.5 -> 392
    assert g.fx == pytest.approx(500 * 1.05 * s)
    assert g.fy == pytest.approx(500 * 1.05 * s * 392 / 388.5)


def _sequence(dataset: str, cam: CameraModel) -> Sequence:
    calib = Calibration(cam, np.eye(4), TUMVI_IMU_NOISE)
    imu = ImuData(np.arange(3, dtype=np.int64), np.zeros((3, 3)), np.zeros((3, 3)))
    frames = CameraFrames(np.arange(2, dtype=np.int64), [Path("a"), Path("b")])
    return Sequence("s", Path("."), dataset, calib, imu, frames)


def test_model_grid_for_uses_profiles_only_for_the_dataset_rig():
    assert model_grid_for(_sequence("euroc", EUROC_CAM0)) is MODEL_GRID_PROFILES["euroc"]
    assert model_grid_for(_sequence("tumvi", TUMVI_512)) is MODEL_GRID_PROFILES["tumvi"]
    assert model_grid_for(_sequence("tumvi", TUMVI_1024)) is MODEL_GRID_PROFILES["tumvi"]
    other = CameraModel("pinhole", 640, 480, [500.0, 500.0, 320.0, 240.0])
    g = model_grid_for(_sequence("tumvi", other))
    assert g.name.startswith("derived") and g.height == 392
    assert model_grid_for(_sequence("tumvi", other)) is g  # derived once: maps stay cached
    # A radtan camera of another size is not the EuRoC rig even if the dataset says euroc.
    small = CameraModel("pinhole-radtan", 640, 480, EUROC_CAM0.intrinsics, EUROC_CAM0.distortion)
    assert model_grid_for(_sequence("euroc", small)) is not MODEL_GRID_PROFILES["euroc"]


def test_camera_value_equality():
    twin = CameraModel("equidistant", 512, 512, list(TUMVI_512.intrinsics), TUMVI_512.distortion)
    assert twin == TUMVI_512 and hash(twin) == hash(TUMVI_512)
    assert twin != TUMVI_1024


def test_bad_camera_parameters():
    with pytest.raises(ConfigError, match="camera.model"):
        CameraModel("omni", 10, 10, [1, 1, 5, 5])
    with pytest.raises(ConfigError, match="camera.distortion"):
        CameraModel("equidistant", 10, 10, [1, 1, 5, 5], [0.1, 0.2])
    with pytest.raises(ConfigError, match="camera.intrinsics"):
        CameraModel("pinhole", 10, 10, [0, 1, 5, 5])
