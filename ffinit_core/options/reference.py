"""The option table as a Markdown reference (docs/options.md): one row per option with its
group, default, the dataset profiles' values where they differ, unit, range and meaning.

Written by ``benchmarks/write_options_doc.py``; tests/test_docs_reference.py fails when the
file differs from the table, and when a doc names an option beside a number that neither
its default nor a dataset profile sets.
"""

from __future__ import annotations

from ffinit_core.options.config import DATASET_PROFILES, GROUPS
from ffinit_core.options.spec import OPTIONS

HEADER = (
    "# Options (reference)\n\n"
    "Generated from the option table (`ffinit_core/options/`) by "
    "`python benchmarks/write_options_doc.py`; do not edit by hand "
    "(tests/test_docs_reference.py fails when it is out of date). Every CLI takes `--name`, "
    "`--set name=value` and a YAML file of `name: value`; `ffinit-run --describe` prints the "
    "same table with the values a run resolves. A dataset profile (`dataset`) replaces the "
    "defaults of its column.\n"
)


def _cell(value: object) -> str:
    text = "none" if value is None else repr(value) if isinstance(value, str) else str(value)
    return text.replace("|", "\\|")


def options_markdown() -> str:
    """The reference document, one table per group in the table's order."""
    profiles = list(DATASET_PROFILES)
    out = [HEADER]
    titles = {"": "the attempt", **{g: (GROUPS[g].__doc__ or g).strip().split("\n")[0]
                                    for g in GROUPS}}  # fmt: skip
    for group, title in titles.items():
        rows = [s for s in OPTIONS.values() if s.group == group]
        if not rows:
            continue
        out.append(f"\n## {group or 'attempt'}\n\n{title}\n")
        cols = ["option", "default", *(f"{p} profile" for p in profiles), "unit", "valid",
                "sweep", "meaning"]  # fmt: skip
        out.append("| " + " | ".join(cols) + " |")
        out.append("|" + "---|" * len(cols))
        for s in rows:
            per = [_cell(DATASET_PROFILES[p][s.name]) if s.name in DATASET_PROFILES[p] else ""
                   for p in profiles]  # fmt: skip
            alias = f" (also {', '.join(f'`{a}`' for a in s.aliases)})" if s.aliases else ""
            out.append(
                f"| `{s.name}`{alias} | {_cell(s.default)} | " + " | ".join(per)
                + f" | {s.unit} | {s.expected()} | {'yes' if s.sweep else ''} | "
                + s.doc.replace("|", "\\|").replace("\n", " ") + " |"
            )
    return "\n".join(out) + "\n"
