"""The compiled kernels' cache (ffinit_core/jit.py): where it lives, that a second process
loads instead of compiling, that a folder that cannot be written does not break the import,
and that an FF attempt calls its kernels only at the types jit.warm() compiles (the test
session warms them once, so the workers load them)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

_PROBE = textwrap.dedent(
    """
    import json, sys
    sys.path.insert(0, sys.argv[1])
    import numba
    from ffinit_core import jit
    import probe_kernel
    value = probe_kernel.twice(21.0)
    stats = probe_kernel.twice.stats
    print(json.dumps({"cache_dir": None if jit.CACHE_DIR is None else str(jit.CACHE_DIR),
                      "numba_dir": numba.config.CACHE_DIR, "value": value,
                      "hits": sum(stats.cache_hits.values()),
                      "misses": sum(stats.cache_misses.values())}))
    """
)


def _probe(tmp_path: Path, **env: str) -> dict:
    """A fresh process that decorates a tiny kernel with jit.njit and calls it once."""
    mod = tmp_path / "mods"
    mod.mkdir(exist_ok=True)
    (mod / "probe_kernel.py").write_text(
        "from ffinit_core.jit import njit\n\n\n@njit\ndef twice(x):\n    return 2.0 * x\n"
    )
    full = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME")}
    full.update(env, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", _PROBE, str(mod)], env=full, check=True,
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_the_cache_is_in_the_user_cache_folder_and_a_second_process_loads_from_it(tmp_path):
    xdg = tmp_path / "xdg"
    first = _probe(tmp_path, XDG_CACHE_HOME=str(xdg))
    expected = str(xdg / "ffinit" / "numba")
    assert first["cache_dir"] == expected and first["numba_dir"] == expected
    assert first["value"] == 42.0 and first["misses"] == 1 and first["hits"] == 0
    assert any((xdg / "ffinit" / "numba").rglob("probe_kernel.twice-*.nbi"))
    second = _probe(tmp_path, XDG_CACHE_HOME=str(xdg))
    assert second["hits"] == 1 and second["misses"] == 0


@pytest.mark.slow
def test_numba_cache_dir_wins_and_an_unwritable_one_falls_back_to_a_temporary_folder(tmp_path):
    given = tmp_path / "given"
    assert _probe(tmp_path, NUMBA_CACHE_DIR=str(given))["cache_dir"] == str(given)
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    out = _probe(tmp_path, NUMBA_CACHE_DIR=str(blocker / "numba"))  # cannot be created
    assert out["value"] == 42.0
    assert out["cache_dir"] is not None and Path(out["cache_dir"]).name.startswith("ffinit-numba-")


def test_an_ff_attempt_uses_only_the_types_warm_compiles():
    import numba

    from ffinit_core import jit
    from ffinit_core.options import InitConfig
    from ffinit_core.pipeline import initialize  # imports every kernel module
    from ffinit_core.session import load_sequence
    from ffinit_core.types import NS_PER_S

    modules = jit.warm()
    kernels = {}
    for name in modules:
        mod = sys.modules[name]
        for attr in dir(mod):
            fn = getattr(mod, attr)
            if isinstance(fn, numba.core.registry.CPUDispatcher) and fn.signatures:
                kernels[f"{name}.{attr}"] = len(fn.signatures)
    assert kernels, "warm() compiled no kernel"
    seq = load_sequence("room1")
    cfg = InitConfig.for_dataset(seq.dataset, method="ff", model="vggt")
    res = initialize(seq, seq.t0_ns + int(12.5 * NS_PER_S), cfg)
    assert res.success, res.failure
    for name, count in kernels.items():
        mod, attr = name.rsplit(".", 1)
        assert len(getattr(sys.modules[mod], attr).signatures) == count, (
            f"{name} compiled again for other argument types"
        )
