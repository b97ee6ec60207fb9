"""Compiled kernels: numba's ``njit`` with its on-disk cache in one user cache folder.

Every kernel module decorates with :func:`njit` from here (never numba's directly), so the
cache folder is set once, before any kernel is compiled or loaded:

* ``NUMBA_CACHE_DIR`` when the caller set it; otherwise ``$XDG_CACHE_HOME/ffinit/numba``
  (``~/.cache/ffinit/numba``). Numba's default would write next to the sources
  (``__pycache__``), which a read-only site-packages does not allow; a user folder works for
  an editable and a non-editable install alike.
* numba reads ``NUMBA_CACHE_DIR`` into ``numba.config.CACHE_DIR`` when it is first imported,
  and its cache locator reads ``config.CACHE_DIR`` when a function is decorated: so both
  are set here (numba may have been imported before this module).
* A cached kernel is keyed by the content hash of its source file, its signature and the
  CPU; a changed file compiles again on first use. An unwritable folder makes numba skip
  the cache (every process compiles), never fail.

Kernels are compiled with ``error_model="numpy"``: a division by zero gives inf / NaN as
the numpy code it replaces does, not an exception.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any


def cache_dir() -> Path:
    """The folder numba caches compiled kernels in (see the module doc)."""
    given = os.environ.get("NUMBA_CACHE_DIR")
    if given:
        return Path(given)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "ffinit" / "numba"


os.environ["NUMBA_CACHE_DIR"] = str(cache_dir())

import numba  # noqa: E402 - after the cache folder is set

numba.config.CACHE_DIR = os.environ["NUMBA_CACHE_DIR"]


def njit(fn: Callable[..., Any] | None = None, **options: Any):
    """numba.njit with the project's defaults: on-disk cache, numpy's error model."""
    options = {"cache": True, "error_model": "numpy", **options}
    if fn is None:
        return numba.njit(**options)
    return numba.njit(**options)(fn)
