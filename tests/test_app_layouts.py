"""The layouts: defined in code, written as .rbl, loadable by rerun as ffinit blueprints."""

from __future__ import annotations

from pathlib import Path

from rerun.chunk import RrdReader

from layouts.blueprints import APPLICATION_ID, LAYOUTS, write_rbl

SHIPPED = Path(__file__).resolve().parents[1] / "layouts"


def test_write_rbl_gives_one_blueprint_store_per_layout(tmp_path):
    paths = write_rbl(tmp_path)
    assert sorted(p.name for p in paths) == sorted(f"{n}.rbl" for n in LAYOUTS)
    for p in paths:
        reader = RrdReader(str(p))
        assert reader.recordings() == []
        (bp,) = reader.blueprints()
        assert bp.application_id == APPLICATION_ID


def test_shipped_rbl_files_exist_and_load():
    for name in LAYOUTS:
        (bp,) = RrdReader(str(SHIPPED / f"{name}.rbl")).blueprints()
        assert bp.application_id == "ffinit"
