"""The sequences a run reads: the rendered samples, or (``--quick``) short pieces of them."""

from __future__ import annotations

import time
from collections.abc import Iterable
from pathlib import Path

from reproduce.paths import SAMPLES

#: Quick mode: a piece of every sequence (twins from start_s + offset; degraded from 0).
QUICK_TWIN = (20.0, 11.0)  # offset, duration (s): one 10 s segment
QUICK_DEGRADED_S = 8.0


def quick_piece(name: str, pieces: Path, progress: bool = True) -> Path:
    """A short piece of sample ``name`` as its own sample folder, rendered (cached)."""
    import yaml

    from ffinit_core.sim.samples import ensure_rendered
    from ffinit_core.sim.spec import load_spec

    spec = load_spec(SAMPLES / name / "spec.yaml")
    traj = dict(spec["trajectory"])
    if traj.get("type") == "replay":
        offset, duration = QUICK_TWIN
        traj["gt_file"] = str((SAMPLES / name / traj["gt_file"]).resolve())
        traj["start_s"] = float(traj.get("start_s", 0.0)) + offset
        spec["duration_s"] = duration
    else:
        spec["duration_s"] = QUICK_DEGRADED_S
    spec["trajectory"] = traj
    folder = pieces / name
    folder.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump(spec, sort_keys=True)
    if not (folder / "spec.yaml").is_file() or (folder / "spec.yaml").read_text() != text:
        from ffinit_core.io.atomic import write_text_atomic

        write_text_atomic(folder / "spec.yaml", text)
    return ensure_rendered(folder, progress=progress)


def sequence_paths(
    names: Iterable[str], quick: bool, work: Path, progress: bool = True
) -> dict[str, str]:
    """label -> folder holding mav0 (rendered now when missing)."""
    import ffinit_core.sim  # noqa: F401 - registers the sample renderer with the catalog
    from ffinit_core.io.catalog import resolve_sequence

    out = {}
    for name in names:
        t0 = time.perf_counter()
        path = quick_piece(name, work / "pieces", progress) if quick else resolve_sequence(name)
        out[name] = str(path)
        dt = time.perf_counter() - t0
        if dt > 2:
            print(f"[reproduce] {name}: rendered in {dt:.0f} s", flush=True)
    return out


def rendered_paths(names: Iterable[str], quick: bool, base: Path) -> dict[str, str] | None:
    """label -> rendered folder, without rendering (None when one is missing)."""
    out = {}
    for name in names:
        path = (base / "pieces" / name if quick else SAMPLES / name) / "render"
        if not (path / "mav0").is_dir():
            return None
        out[name] = str(path)
    return out
