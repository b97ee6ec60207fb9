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
  CPU; a changed file compiles again on first use. If that folder cannot be written, a
  per-user temporary folder is used; if neither can, kernels are not cached (numba would
  refuse to decorate a cached function without a writable folder: an import error).

Kernels are compiled with ``error_model="numpy"``: a division by zero gives inf / NaN as
the numpy code it replaces does, not an exception.

A kernel compiles one specialization per argument types (dtype, ndim, layout): callers pass
C-contiguous float64 / int64 arrays, and every kernel module registers (:func:`warm_up`) a
function that calls its kernels once on tiny inputs of those types. :func:`warm` runs them
(compiling what the cache lacks): the test session does it once before its workers start,
so they load instead of compiling each. This module imports nothing of the project.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


def cache_dir() -> Path | None:
    """The folder numba caches compiled kernels in (see the module doc): the first writable
    of NUMBA_CACHE_DIR (or the user cache folder) and a per-user temporary folder; None when
    neither is (then kernels are not cached: every process compiles them)."""
    given = os.environ.get("NUMBA_CACHE_DIR")
    if given:
        first = Path(given)
    else:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        first = Path(base) / "ffinit" / "numba"
    user = os.getuid() if hasattr(os, "getuid") else "user"
    for folder in (first, Path(tempfile.gettempdir()) / f"ffinit-numba-{user}"):
        if _writable(folder):
            return folder
    return None


CACHE_DIR = cache_dir()
if CACHE_DIR is not None:
    os.environ["NUMBA_CACHE_DIR"] = str(CACHE_DIR)

import numba  # noqa: E402 - after the cache folder is set

if CACHE_DIR is not None:
    numba.config.CACHE_DIR = str(CACHE_DIR)


def njit(fn: Callable[..., Any] | None = None, **options: Any):
    """numba.njit with the project's defaults: on-disk cache, numpy's error model."""
    options = {"cache": CACHE_DIR is not None, "error_model": "numpy", **options}
    if fn is None:
        return numba.njit(**options)
    return numba.njit(**options)(fn)


_WARM_UPS: list[Callable[[], None]] = []


def warm_up(fn: Callable[[], None]) -> Callable[[], None]:
    """Register a kernel module's warm-up: a function that calls each of its kernels once
    on tiny inputs of the types the code passes (decorator)."""
    _WARM_UPS.append(fn)
    return fn


def kernel_modules() -> list[str]:
    """The modules imported so far that registered a warm-up."""
    return [fn.__module__ for fn in _WARM_UPS]


def warm() -> list[str]:
    """Compile, or load from the cache, every kernel of the modules imported so far (each
    registers its warm-up when imported: import ffinit_core.pipeline first for all of
    them); returns those modules' names."""
    for fn in _WARM_UPS:
        fn()
    return kernel_modules()
