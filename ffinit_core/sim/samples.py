"""Shipped sample sequences: specs in sample_data/<name>/, frames rendered on first use.

The rendered folder is sample_data/<name>/render/ (gitignored) and holds the hash of the
spec, of the trajectory file it replays and of the registry's world values for its rig and
scene that produced it: a changed spec or registry value re-renders.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import tempfile
from pathlib import Path

from ffinit_core.errors import DataError
from ffinit_core.io.atomic import write_text_atomic
from ffinit_core.sim.generate import generate
from ffinit_core.sim.spec import load_spec, normalize_spec
from ffinit_core.world import REGISTRY, SIM_AREAS

RENDER_DIR = "render"
HASH_FILE = "spec.sha256"
#: Bump when the simulator's output changes for the same spec (renderer, texture, writer).
SIM_VERSION = 3


def spec_hash(sample_dir: Path) -> str:
    """Hash of the normalized spec, the registry's world values of its rig and scene, the
    replayed trajectory file and SIM_VERSION."""
    spec = normalize_spec(load_spec(sample_dir / "spec.yaml"))
    h = hashlib.sha256(json.dumps(spec, sort_keys=True).encode())
    world = REGISTRY.values(SIM_AREAS, {"rig": spec["rig"], "scene": spec["scene"]})
    h.update(json.dumps(world, sort_keys=True, default=list).encode())
    h.update(str(SIM_VERSION).encode())
    if spec["trajectory"]["type"] == "replay":
        gt = Path(spec["trajectory"]["gt_file"])
        gt = gt if gt.is_absolute() else sample_dir / gt
        if gt.is_file():
            h.update(gt.read_bytes())
    return h.hexdigest()


def ensure_rendered(sample_dir: Path | str, progress: bool = True) -> Path:
    """The folder holding mav0/ for a sample: rendered now if missing or out of date."""
    sample_dir = Path(sample_dir)
    if not (sample_dir / "spec.yaml").is_file():
        raise DataError(sample_dir / "spec.yaml", None, "a sample spec (sample_data/<name>/)")
    out = sample_dir / RENDER_DIR
    want = spec_hash(sample_dir)
    stamp = out / HASH_FILE

    def fresh() -> bool:
        return (out / "mav0").is_dir() and stamp.is_file() and stamp.read_text().strip() == want

    if fresh():
        return out
    # One renderer at a time (a viewer and an evaluation may start together): the second
    # waits for the lock and then finds the render fresh.
    key = hashlib.sha1(str(sample_dir.resolve()).encode()).hexdigest()[:16]
    with open(Path(tempfile.gettempdir()) / f"ffinit-render-{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if not fresh():
                spec = load_spec(sample_dir / "spec.yaml")
                generate(spec, out, base_dir=sample_dir, progress=progress)
                write_text_atomic(stamp, want + "\n")
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return out
