"""docs/simulation.md and docs/emulator.md hold the registry's tables as the registry gives
them (benchmarks/write_registry_docs.py writes them; this fails when one is stale)."""

from __future__ import annotations

from pathlib import Path

import pytest

from ffinit_core.world import REGISTRY
from ffinit_core.world.tables import TABLES, markdown_table, replace_tables, tables_in

DOCS = Path(__file__).resolve().parents[1] / "docs"
WHERE = {"sensors": "simulation.md", "images": "simulation.md", "emulator": "emulator.md"}


@pytest.mark.parametrize("name", sorted(TABLES))
def test_doc_table_is_the_registry(name):
    text = (DOCS / WHERE[name]).read_text()
    tables = tables_in(text)
    assert name in tables, f"docs/{WHERE[name]} has no '{name}' registry table"
    assert tables[name] == markdown_table(REGISTRY, TABLES[name]), (
        f"docs/{WHERE[name]}: the '{name}' table is stale; run "
        "python benchmarks/write_registry_docs.py"
    )


def test_every_entry_has_a_row_and_a_stale_table_is_seen():
    rows = "\n".join(markdown_table(REGISTRY, a) for a in TABLES.values())
    for e in REGISTRY.entries:
        assert f"| `{e.name}` | {e.scope} |" in rows, (e.name, e.scope)
    # not vacuous: a changed value makes the doc's table differ
    text = (DOCS / "simulation.md").read_text()
    row = "| `imu.gyro_noise` | euroc | 0.0001697 |"
    edited = text.replace(row, "| `imu.gyro_noise` | euroc | 1 |")
    assert edited != text
    assert tables_in(edited)["sensors"] != markdown_table(REGISTRY, TABLES["sensors"])
    assert replace_tables(edited, REGISTRY) == text
