"""Two ``ffinit-predict`` processes on one cache folder at the same time corrupt nothing.

The cache is what several writers share on a cluster (DESIGN §11): entries are named by
their key and written to a temporary file that is renamed. Two real processes (the CLI's
``main``) start together behind a barrier on the same 8 windows of room1, so both compute
and write the same entries at the same moments; a reader in this process reads every version
of every entry it sees meanwhile. The truth: the entries of one run alone, byte for byte.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

from app import cli_predict
from ffinit_core.models.cache import read_entry, verify_cache

ROOT = Path(__file__).resolve().parents[1]
ARGS = ["--seq", "room1", "--model", "emulator:vggt", "--limit", "8", "--quiet"]

WRITER = """
import sys, time
from pathlib import Path
from app import cli_predict
import ffinit_core.models.emulator, ffinit_core.init.window  # imported before the start
cli_predict._sequence("room1", None)  # read before the start: both begin level
flags, me = Path(sys.argv[1]), sys.argv[2]
(flags / f"ready.{me}").write_text("")
while not (flags / "go").exists():
    time.sleep(0.005)
sys.exit(cli_predict.main(sys.argv[3:]))
"""


def _race(tmp_path: Path, prepare=None) -> tuple[Path, Path, list, set, list]:
    """ref (one run alone), the shared cache after two concurrent runs, their (stdout,
    stderr), the entry versions the reader saw and the bad ones among them. ``prepare``
    (cache folder) runs before the two writers start."""
    ref, cache, flags = tmp_path / "ref", tmp_path / "shared", tmp_path / "flags"
    flags.mkdir()
    assert cli_predict.main([*ARGS, "--out", str(ref)]) == 0
    if prepare is not None:
        prepare(ref, cache)
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", WRITER, str(flags), str(i), *ARGS, "--out", str(cache)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=ROOT,
        )
        for i in range(2)
    ]
    deadline = time.monotonic() + 120
    while len(list(flags.glob("ready.*"))) < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    (flags / "go").write_text("")

    seen, bad = set(), []

    def reader() -> None:  # every version (inode) of every named entry must read back whole
        while any(p.poll() is None for p in procs):
            for path in cache.glob("*.npz") if cache.is_dir() else ():
                try:
                    version = (path.name, path.stat().st_ino)
                except FileNotFoundError:
                    continue
                if version not in seen:
                    seen.add(version)
                    entry = read_entry(path)
                    if not entry.ok:
                        bad.append((path.name, entry.problem, version[1]))
            time.sleep(0.005)

    thread = threading.Thread(target=reader)
    thread.start()
    outs = [p.communicate(timeout=300) for p in procs]
    thread.join()
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err[-2000:]
        assert "Traceback" not in err, err[-2000:]
    return ref, cache, outs, seen, bad


def _same_entries(ref: Path, cache: Path) -> None:
    names = sorted(p.name for p in ref.iterdir())
    assert len(names) == 8
    assert sorted(p.name for p in cache.iterdir()) == names  # no temporary file left behind
    for name in names:
        assert (cache / name).read_bytes() == (ref / name).read_bytes(), name
    assert verify_cache(cache) == []


def test_two_concurrent_predict_runs_on_one_cache(tmp_path, capsys):
    ref, cache, outs, seen, bad = _race(tmp_path)
    capsys.readouterr()
    for _, err in outs:
        assert "CacheWarning" not in err, err[-2000:]
    computed = [int(re.search(r"(\d+) computed", out).group(1)) for out, _ in outs]
    # both wrote entries of the same windows (8 windows, more than 8 writes): a real race
    assert sum(computed) > 8, computed
    assert not bad and seen, bad
    _same_entries(ref, cache)


def test_corrupt_entries_are_reported_and_recomputed_by_two_concurrent_writers(tmp_path):
    """Four of the eight entries damaged as a crash or a bad copy leaves them (truncated, a
    flipped byte in the points, garbage, empty) before two runs start on the folder: each
    damaged entry is reported by name (CacheWarning) and recomputed, the intact four are
    kept, and the folder ends as the reference, byte for byte."""
    damaged: dict[str, str] = {}

    def prepare(ref: Path, cache: Path) -> None:
        shutil.copytree(ref, cache)
        names = sorted(p.name for p in cache.iterdir())
        for how, name in zip(("truncated", "flipped", "garbage", "empty"), names[::2], strict=True):
            path = cache / name
            raw = bytearray(path.read_bytes())
            if how == "truncated":
                raw = raw[: len(raw) // 3]
            elif how == "flipped":
                raw[len(raw) // 2] ^= 0x5A  # inside points_C0: the zip CRC catches it
            elif how == "garbage":
                raw = bytearray(b"\x00garbage" * 50)
            else:
                raw = bytearray()
            path.write_bytes(bytes(raw))
            damaged[name] = how
        assert len(verify_cache(cache)) == 4

    ref, cache, outs, seen, bad = _race(tmp_path, prepare)
    err = "".join(e for _, e in outs)
    for name in damaged:  # reported by name, by one writer or both
        assert re.search(rf"{re.escape(name)}: .*recomputing", err), (name, err[-2000:])
    computed = [int(re.search(r"(\d+) computed", out).group(1)) for out, _ in outs]
    cached = [int(re.search(r"(\d+) already cached", out).group(1)) for out, _ in outs]
    assert 4 <= sum(computed) <= 8 and all(c >= 4 for c in cached), (computed, cached)
    # the reader saw only the damaged versions as bad, never a new entry half written
    assert {name for name, _, _ in bad} <= set(damaged)
    _same_entries(ref, cache)
