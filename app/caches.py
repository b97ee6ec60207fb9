"""What the debugger keeps in memory, each bounded by a count (and so by bytes): the
session's caches as the app sizes them, ``app_session`` building the session with them.
docs/app.md ("Memory") lists every bound with its bytes on room1.

A long session (issue 30: 288 MB -> 1488 MB over a 45 min walk, stepping at method switches
and seeds) fills each cache to its bound once; the bounds here keep the app within its
share of the 900 MB budget beside the Rerun server (``--server-memory-limit``).
"""

from __future__ import annotations

from functools import partial
from typing import Any

#: Predictions memoized per (model, seed), and windows in the window memo (the session's
#: ``memo_size``): ~16 MB a room1 prediction (5 point maps of 518 x 392 x 4 floats).
MEMO_SIZE = 2
#: The emulator's error-free frames kept per (model, seed): ~1.6 MB a room1 frame (depth and
#: masks on the model grid); 16 cover three windows' keyframes (a window's are never another
#: window's: keyframes move with the window), where the core's default of 64 served sweeps.
TRUE_FRAMES = 16


def app_session(sequence: Any, **kwargs: Any) -> Any:
    """The app's InitializerSession on ``sequence`` (kwargs: base, config_file, cache_dir, ...)
    with the caches above; the model factory stays picklable (why?'s worker pool)."""
    from ffinit_core.models.factory import make_model
    from ffinit_core.session import InitializerSession

    kwargs.setdefault("memo_size", MEMO_SIZE)
    kwargs.setdefault("make_model", partial(make_model, cache_frames=TRUE_FRAMES))
    return InitializerSession(sequence, **kwargs)
