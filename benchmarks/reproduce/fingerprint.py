"""What a run's numbers depend on: the hashes in a run's folder path.

``Workspace.folder(run)`` is ``base/<run_fingerprint>/runs/<name>-<params_hash>``: a change of
the core's sources (NOT_NUMBERS aside) or of the default options moves a run to a new folder
(recomputed, never mixed with older results; ``--older`` reads the older folders, flagged).
"""

from __future__ import annotations

import functools
import hashlib
import json
import subprocess
from collections.abc import Iterable
from typing import Any

from reproduce.paths import ROOT


def params_hash(obj: Any) -> str:
    """Short hash of a JSON-able value (dict keys sorted)."""
    return hashlib.sha1(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:10]


def code_fingerprint(parts: Iterable[str] = ("",), skip: Iterable[str] = ()) -> str:
    """Hash of the core's sources under ``parts`` (sub-paths of ffinit_core/) except those
    under ``skip``: results computed by other code are not reused."""
    core = ROOT / "ffinit_core"
    skip = tuple(core / k for k in skip)
    files = set()
    for part in parts:
        q = core / part
        files |= {q} if q.is_file() else set(q.rglob("*.py"))
    h = hashlib.sha1()
    for q in sorted(f for f in files if not any(f.is_relative_to(k) for k in skip)):
        h.update(q.relative_to(ROOT).as_posix().encode())
        h.update(q.read_bytes())
    return h.hexdigest()[:10]


def defaults_hash(drop: Iterable[str] = ()) -> str:
    """Hash of the default option values of every dataset profile (``drop``: groups left
    out), standing in for the option table (options/), whose table grows with every feature."""
    from ffinit_core.options import DATASET_PROFILES, resolve_config

    cfgs = {str(d): resolve_config(d).to_dict() for d in (None, *DATASET_PROFILES)}
    cfgs = {d: {k: v for k, v in c.items() if k not in drop} for d, c in cfgs.items()}
    return params_hash(cfgs)


#: Core modules that run or explain attempts without changing one's numbers (worker pools,
#: the counterfactual explanation and its tables): left out of the run fingerprint, so that
#: a change there does not recompute hours of runs. (``explain`` as a module or a package.)
NOT_NUMBERS = ("session_pool.py", "explain.py", "explain", "eval/engine.py", "eval/causes.py")


@functools.cache
def run_fingerprint(track: bool) -> str:
    """What a run's numbers depend on. Initialization only: the core's sources but the
    harness (eval/: it runs the protocol, it does not change an attempt) and tracking
    (track/), with the default options instead of options.py. A tracked run adds track/,
    eval/ and the tracking options. So merging the tracker recomputes the tracked runs only."""
    base = code_fingerprint(skip=("track", "eval", "options.py", "options", *NOT_NUMBERS))
    base += defaults_hash(("track",))
    if track:
        base += code_fingerprint(("track", "eval"), skip=NOT_NUMBERS) + defaults_hash()
    return hashlib.sha1(base.encode()).hexdigest()[:10]


#: What a prediction depends on (the emulator, the rendered sequence, its reading, the
#: model grid): the prediction cache is keyed by these sources only, so a change elsewhere
#: (tracking, the protocol) recomputes the runs but reuses the predictions.
PREDICTION_CODE = ("models", "sim", "io", "camera.py", "types.py")


def git(*args: str) -> str:
    """``git args`` in the repository ("?" when git or the repository is not there)."""
    try:
        return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True,
                              check=True).stdout.strip()  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return "?"
