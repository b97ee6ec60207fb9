"""Write outputs atomically: to a temporary file beside the target, then rename."""

from __future__ import annotations

import contextlib
import os
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def atomic_path(target: Path | str, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path in the target's folder; rename it onto target on success.

    On an exception the temporary file is removed and the target is left untouched.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix, dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    # mkstemp creates the file readable by its owner only; an output should get the
    # permissions any new file gets (0666 less the umask).
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)
    try:
        yield tmp_path
        os.replace(tmp_path, target)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_text_atomic(target: Path | str, text: str) -> None:
    with atomic_path(target) as tmp:
        tmp.write_text(text)


#: atomic_path's temporary names: ``.<target name>.<8 random chars from mkstemp><suffix>``.
_TEMPORARY = re.compile(r"^\.(?P<target>.+)\.[A-Za-z0-9_]{8}(\.[A-Za-z0-9.]+)?$")


def remove_stale_temporaries(
    folder: Path | str, names: set[str] | None = None, keep_suffixes: tuple[str, ...] = ()
) -> list[Path]:
    """Delete the temporary files a process killed inside ``atomic_path`` left in ``folder``
    and its subfolders (its targets were never touched); only for a folder with one writer.

    names: the target names to clean (None: any); keep_suffixes: temporaries left alone (of
    files other processes may be writing now). Returns the removed paths.
    """
    removed = []
    for path in sorted(Path(folder).rglob(".*")):
        m = _TEMPORARY.match(path.name)
        if keep_suffixes and path.name.endswith(keep_suffixes):
            continue
        if m and path.is_file() and (names is None or m["target"] in names):
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed
