"""CameraFrames keeps decoded images: same pixels as the file, read-only, bounded."""

import cv2
import numpy as np
import pytest

from ffinit_core.types import CameraFrames


def test_cached_images_equal_the_files_and_are_bounded(tmp_path):
    rng = np.random.default_rng(0)
    paths = []
    for k in range(5):
        path = tmp_path / f"{k}.png"
        cv2.imwrite(str(path), rng.integers(0, 255, (12, 16), dtype=np.uint8))
        paths.append(path)
    frames = CameraFrames(np.arange(5, dtype=np.int64), paths, cache_size=3)
    for k in [0, 1, 2, 3, 4, 1, 4]:
        img = frames.load_image(k)
        assert np.array_equal(img, cv2.imread(str(paths[k]), cv2.IMREAD_GRAYSCALE))
        with pytest.raises(ValueError):
            img[0, 0] = 1  # shared between callers: must not be written in place
    assert list(frames._images) == [paths[3], paths[1], paths[4]]
