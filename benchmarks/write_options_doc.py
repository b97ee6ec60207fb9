"""Regenerate docs/options.md from the option table.

    python benchmarks/write_options_doc.py          # rewrite docs/options.md
    python benchmarks/write_options_doc.py --check  # exit 1 if it is out of date
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ffinit_core.io.atomic import write_text_atomic  # noqa: E402
from ffinit_core.options.reference import options_markdown  # noqa: E402

DOC = ROOT / "docs" / "options.md"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="only report whether it is out of date")
    args = ap.parse_args(argv)
    new = options_markdown()
    current = DOC.read_text() if DOC.exists() else ""
    if new == current:
        return 0
    if args.check:
        print(f"out of date: {DOC.relative_to(ROOT)} (run benchmarks/write_options_doc.py)")
        return 1
    write_text_atomic(DOC, new)
    print(f"rewrote: {DOC.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
