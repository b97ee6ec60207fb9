"""TUM trajectory files: exact round trip, atomic write, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ffinit_core.errors import DataError
from ffinit_core.io.trajectory import read_tum, write_tum


def test_round_trip_exact_times(tmp_path):
    rng = np.random.default_rng(0)
    t_ns = 1520530308189679351 + np.cumsum(rng.integers(1, 10**8, size=50))
    p = rng.normal(size=(50, 3))
    q = Rotation.random(50, random_state=1).as_quat()
    path = write_tum(tmp_path / "out" / "traj.tum", t_ns, p, q)
    t2, p2, q2 = read_tum(path)
    np.testing.assert_array_equal(t2, t_ns)  # nanosecond keys survive the seconds column
    np.testing.assert_allclose(p2, p, atol=1e-9)
    np.testing.assert_allclose(q2, q, atol=1e-9)
    first = path.read_text().splitlines()[1].split()
    assert len(first) == 8
    assert float(first[0]) == pytest.approx(t_ns[0] / 1e9)
    assert [f for f in path.parent.iterdir()] == [path]  # no temporary file left


def test_reads_evo_style_float_seconds(tmp_path):
    path = tmp_path / "t.txt"
    path.write_text("1.5 0 0 0 0 0 0 1\n2.25e0 1 2 3 0 0 0 1\n")
    t, p, _ = read_tum(path)
    np.testing.assert_array_equal(t, [1_500_000_000, 2_250_000_000])
    np.testing.assert_allclose(p[1], [1, 2, 3])


def test_bad_tum_files(tmp_path):
    path = tmp_path / "t.txt"
    path.write_text("1.0 0 0 0 0 0 0 1\n0.5 0 0 0 0 0 0 1\n")
    with pytest.raises(DataError) as info:
        read_tum(path)
    assert info.value.line == 2 and "increasing" in str(info.value)
    path.write_text("1.0 0 0 0 0 0 1\n")
    with pytest.raises(DataError, match="8 columns"):
        read_tum(path)
    with pytest.raises(DataError, match="as many positions"):
        write_tum(tmp_path / "x.tum", [1, 2], np.zeros((3, 3)), np.zeros((2, 4)))
    assert not (tmp_path / "x.tum").exists()
