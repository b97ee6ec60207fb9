"""Atomic outputs: complete or absent, with ordinary file permissions."""

import os

import pytest

from ffinit_core.io.atomic import atomic_path, write_text_atomic


def test_output_is_written_with_the_umask_permissions(tmp_path):
    target = tmp_path / "out" / "summary.md"
    write_text_atomic(target, "hello")
    umask = os.umask(0)
    os.umask(umask)
    assert target.read_text() == "hello"
    assert (target.stat().st_mode & 0o777) == (0o666 & ~umask)


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "table.csv"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("crash in the middle")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["table.csv"]
