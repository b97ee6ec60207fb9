"""Where the repository, its samples and the reproduction document are."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "sample_data"
DOC = ROOT / "docs" / "reproduction.md"
