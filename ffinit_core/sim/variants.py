"""Variants of a simulated sequence: its spec with registry parameters set (and optionally
cut to a piece), each rendered once into a sample folder of its own (the render cache:
``samples.ensure_rendered`` re-renders only when the spec or the registry changes).

What a world sweep renders (``ffinit-eval --world``, ``benchmarks/regime_map.py``).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ffinit_core.errors import ConfigError, DataError
from ffinit_core.sim.samples import ensure_rendered, spec_hash
from ffinit_core.sim.spec import load_spec, with_override

SAMPLE_DATA = Path(__file__).resolve().parents[2] / "sample_data"


def sample_folder(seq: str | Path) -> Path:
    """The sample folder (holding spec.yaml) that ``seq`` names: a shipped sample's name or
    a folder with a spec.yaml (DataError otherwise: a real sequence has no spec to vary)."""
    path = Path(seq).expanduser()
    for cand in (path, SAMPLE_DATA / str(seq)):
        if (cand / "spec.yaml").is_file():
            return cand
    if path.name == "render" and (path.parent / "spec.yaml").is_file():
        return path.parent
    raise DataError(
        path, None, "a simulated sequence to re-render: a sample name (sample_data/<name>) or "
        "a folder holding its spec.yaml (a real or already rendered sequence has no spec)",
    )  # fmt: skip


def variant_spec(
    sample_dir: Path,
    overrides: Mapping[str, Any],
    piece: tuple[float, float] | None = None,
) -> dict[str, Any]:
    """The sample's spec with every ``name: value`` of overrides set (``with_override``),
    its trajectory file made absolute (the variant lives elsewhere) and, with ``piece``
    (offset s, duration s), cut to that piece of a replayed trajectory (of any other: its
    first duration s)."""
    spec = load_spec(sample_dir / "spec.yaml")
    traj = dict(spec.get("trajectory") or {})
    if traj.get("type") == "replay" and "gt_file" in traj:
        gt = Path(traj["gt_file"])
        traj["gt_file"] = str(gt if gt.is_absolute() else (sample_dir / gt).resolve())
    if piece is not None:
        offset, duration = (float(x) for x in piece)
        if duration <= 0 or offset < 0:
            raise ConfigError("piece", piece, "an offset >= 0 s and a duration > 0 s")
        if traj.get("type") == "replay":
            traj["start_s"] = float(traj.get("start_s", 0.0)) + offset
        spec["duration_s"] = duration
    spec["trajectory"] = traj
    for name, value in overrides.items():
        spec = with_override(spec, name, value)
    return spec


def render_variant(spec: Mapping[str, Any], folder: Path, progress: bool = True) -> Path:
    """``folder/render`` holding mav0 for spec (rendered when missing or out of date); the
    spec is written to folder/spec.yaml only when it changed."""
    import yaml

    from ffinit_core.io.atomic import write_text_atomic

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump(dict(spec), sort_keys=True)
    path = folder / "spec.yaml"
    if not path.is_file() or path.read_text() != text:
        write_text_atomic(path, text)
    return ensure_rendered(folder, progress=progress)


def variant_hash(folder: Path) -> str:
    """The render hash of a variant's folder (what its frames depend on)."""
    return spec_hash(Path(folder))
