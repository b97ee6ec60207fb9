"""Regenerate the registry's tables in docs/simulation.md and docs/emulator.md.

    python benchmarks/write_registry_docs.py          # rewrite the marked tables in place
    python benchmarks/write_registry_docs.py --check  # exit 1 if a doc is out of date

The tables (ffinit_core/world/tables.py) sit between ``<!-- registry: NAME -->`` and
``<!-- end registry -->``; the rest of each doc is hand-written and left as it is.
tests/test_registry_docs.py fails when a table differs from the registry.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ffinit_core.io.atomic import write_text_atomic  # noqa: E402
from ffinit_core.world import REGISTRY  # noqa: E402
from ffinit_core.world.tables import replace_tables  # noqa: E402

DOCS = (ROOT / "docs" / "simulation.md", ROOT / "docs" / "emulator.md")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="only report docs out of date")
    args = ap.parse_args(argv)
    stale = []
    for doc in DOCS:
        text = doc.read_text()
        new = replace_tables(text, REGISTRY)
        if new != text:
            stale.append(doc)
            if not args.check:
                write_text_atomic(doc, new)
    for doc in stale:
        print(f"{'out of date' if args.check else 'rewrote'}: {doc.relative_to(ROOT)}")
    return 1 if (args.check and stale) else 0


if __name__ == "__main__":
    raise SystemExit(main())
