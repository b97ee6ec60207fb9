"""Two ``ffinit-predict`` processes on one cache folder at the same time corrupt nothing.

The cache is what several writers share on a cluster (DESIGN §11): entries are named by
their key and written to a temporary file that is renamed. Two real processes (the CLI's
``main``) start together behind a barrier on the same 8 windows of room1, so both compute
and write the same entries at the same moments; a reader in this process reads every version
of every entry it sees meanwhile. The truth: the entries of one run alone, byte for byte.
"""

from __future__ import annotations

import re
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


def test_two_concurrent_predict_runs_on_one_cache(tmp_path, capsys):
    ref, cache, flags = tmp_path / "ref", tmp_path / "shared", tmp_path / "flags"
    flags.mkdir()
    assert cli_predict.main([*ARGS, "--out", str(ref)]) == 0
    capsys.readouterr()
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
                        bad.append((path.name, entry.problem))
            time.sleep(0.005)

    thread = threading.Thread(target=reader)
    thread.start()
    outs = [p.communicate(timeout=300) for p in procs]
    thread.join()
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err[-2000:]
        assert "CacheWarning" not in err and "Traceback" not in err, err[-2000:]
    computed = [int(re.search(r"(\d+) computed", out).group(1)) for out, _ in outs]
    # both wrote entries of the same windows (8 windows, more than 8 writes): a real race
    assert sum(computed) > 8, computed
    assert not bad and seen, bad
    names = sorted(p.name for p in ref.iterdir())
    assert len(names) == 8
    assert sorted(p.name for p in cache.iterdir()) == names  # no temporary file left behind
    for name in names:
        assert (cache / name).read_bytes() == (ref / name).read_bytes(), name
    assert verify_cache(cache) == []
