"""CameraFrames keeps decoded images: same pixels as the file, read-only, bounded."""

import cv2
import numpy as np
import pytest

from ffinit_core.types import CameraFrames


def _random_pngs(folder, n: int, shape: tuple[int, int], seed: int) -> list:
    """n random grey PNGs 0.png ... in folder."""
    rng = np.random.default_rng(seed)
    paths = [folder / f"{k}.png" for k in range(n)]
    for path in paths:
        cv2.imwrite(str(path), rng.integers(0, 255, shape, dtype=np.uint8))
    return paths


def test_cached_images_equal_the_files_and_are_bounded(tmp_path):
    paths = _random_pngs(tmp_path, 5, (12, 16), seed=0)
    frames = CameraFrames(np.arange(5, dtype=np.int64), paths, cache_size=3)
    for k in [0, 1, 2, 3, 4, 1, 4]:
        img = frames.load_image(k)
        assert np.array_equal(img, cv2.imread(str(paths[k]), cv2.IMREAD_GRAYSCALE))
        with pytest.raises(ValueError):
            img[0, 0] = 1  # shared between callers: must not be written in place
    assert list(frames._images) == [paths[3], paths[1], paths[4]]


def test_batch_load_decodes_in_parallel_and_matches_single_loads(tmp_path):
    from ffinit_core.errors import DataError

    paths = _random_pngs(tmp_path, 6, (20, 24), seed=1)
    frames = CameraFrames(np.arange(6, dtype=np.int64), paths, cache_size=4)
    batch = frames.load_images([5, 0, 2, 0, 3])  # a repeated frame is decoded once
    for k, img in zip([5, 0, 2, 0, 3], batch, strict=True):
        assert np.array_equal(img, cv2.imread(str(paths[k]), cv2.IMREAD_GRAYSCALE))
        assert not img.flags.writeable
    assert batch[1] is batch[3]
    # least recently used first: the second use of frame 0 moved it after frame 2
    assert list(frames._images) == [paths[5], paths[2], paths[0], paths[3]]
    frames.load_images([1, 2])  # 2 is cached (moves to the end), 1 evicts the oldest (5)
    assert list(frames._images) == [paths[0], paths[3], paths[1], paths[2]]
    frames.image_paths[4] = tmp_path / "gone.png"
    with pytest.raises(DataError, match="gone.png"):
        frames.load_images([0, 4])
