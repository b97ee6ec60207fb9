"""kill -9 while a recording is written leaves the previous .rrd intact and no half file.

Two writers, each in a real process SIGKILLed at random moments:

- "Save recording" (the panel's button and the app's exit call ``RecordingBook.save``): a
  book of 40 attempts of 20 000 points each is saved with ``force`` over a previous
  recording; the kill comes from a timer inside the process at a random fraction (0..1.3) of
  the measured save time.
- ``ffinit-viz --record out.rrd --all --force`` over a previous recording, on a rendered 3 s
  sequence with the noise-free model: killed from outside at random moments, and once
  exactly before the rename (the new file complete, not yet in place).

Truth: the previous file's bytes, or (a kill after the rename) a new file that reads back
whole: every attempt's entity. Never anything else under the final name.
"""

from __future__ import annotations

import hashlib
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
N_ATTEMPTS = 40

SAVER = r"""
import os, signal, sys, threading, time
import numpy as np
import rerun as rr
from app.recording import LogOp, RecordingBook

target, n, delay = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
book = RecordingBook(keep_heavy=None, max_ops=None)
for i in range(n):
    pts = np.random.default_rng(i).normal(size=(20_000, 3)).astype(np.float32)
    when = (("attempt", "sequence", i),)
    book.commit([LogOp(f"world/points/a{i}", rr.Points3D(pts), times=when)])
if delay >= 0:
    threading.Timer(delay, lambda: os.kill(os.getpid(), signal.SIGKILL)).start()
t0 = time.perf_counter()
book.save(target, force=True)
print(time.perf_counter() - t0, flush=True)
"""

RECORD_ALL = r"""
import os, signal, sys
if os.environ.get("KILL_BEFORE_RENAME"):
    real_replace = os.replace
    def replace(src, dst):
        if str(dst).endswith(".rrd"):
            os.kill(os.getpid(), signal.SIGKILL)
        real_replace(src, dst)
    os.replace = replace
from app import cli_viz
sys.exit(cli_viz.main(sys.argv[1:]))
"""


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _entities(path: Path) -> set[str]:
    from app.recording import read_rrd

    return set(read_rrd(path))


def _py(script: str, *args: str, env: dict | None = None, **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", script, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})},
        **kw,
    )


def _only_final_or_temporaries(folder: Path, target: Path) -> None:
    """Nothing but the target and atomic_path's dot-named temporaries in the folder."""
    for p in folder.iterdir():
        assert p == target or p.name.startswith(f".{target.name}."), p


@pytest.mark.slow
def test_kill_during_save_recording_keeps_the_previous_file(tmp_path):
    target = tmp_path / "rec" / "session.rrd"
    proc = _py(SAVER, str(target), "1", "-1")  # the previous recording: one attempt
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    previous = _digest(target)
    assert "world/points/a0" in _entities(target)
    full = tmp_path / "full.rrd"
    proc = _py(SAVER, str(full), str(N_ATTEMPTS), "-1")
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    save_s = float(out.strip())
    want = {f"world/points/a{i}" for i in range(N_ATTEMPTS)}
    assert want <= _entities(full)
    rng = random.Random(18)
    outcomes = []
    for _ in range(6):
        delay = rng.uniform(0.0, 1.3) * save_s
        proc = _py(SAVER, str(target), str(N_ATTEMPTS), f"{delay:.4f}")
        _, err = proc.communicate(timeout=300)
        assert "Traceback" not in err, err
        _only_final_or_temporaries(target.parent, target)
        if _digest(target) == previous:
            outcomes.append("previous intact")
        else:  # the kill came after the rename: the new file, whole
            assert want <= _entities(target), "a half recording under the final name"
            outcomes.append("new complete")
            proc = _py(SAVER, str(target), "1", "-1")  # back to the previous one
            proc.communicate(timeout=300)
            previous = _digest(target)
    print(f"\nsave {save_s:.2f} s; kills: {outcomes}")
    assert outcomes.count("previous intact") >= 1  # at least one kill landed inside the save


@pytest.fixture(scope="module")
def seq3(sim_dir) -> Path:
    return sim_dir(duration_s=3.0)


@pytest.mark.slow
def test_kill_during_record_all_keeps_the_previous_file(seq3, tmp_path):
    target = tmp_path / "out.rrd"
    base = ["--seq", str(seq3), "--record", str(target), "--all", "--model", "perfect"]
    proc = _py(RECORD_ALL, *base)
    t0 = time.monotonic()
    _, err = proc.communicate(timeout=600)
    run_s = time.monotonic() - t0
    assert proc.returncode == 0, err
    previous = _digest(target)
    complete = _entities(target)
    assert any(e.startswith("overview") for e in complete), sorted(complete)[:10]
    # killed before the rename: the new file was complete, the previous one is still there
    proc = _py(RECORD_ALL, *base, "--force", env={"KILL_BEFORE_RENAME": "1"})
    proc.communicate(timeout=600)
    assert proc.returncode == -signal.SIGKILL
    assert _digest(target) == previous
    _only_final_or_temporaries(tmp_path, target)
    # killed from outside at random moments of the run
    rng = random.Random(7)
    for _ in range(2):
        proc = _py(RECORD_ALL, *base, "--force")
        time.sleep(rng.uniform(0.2, 0.9) * run_s)
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=60)
        if proc.returncode == 0 or _digest(target) != previous:
            # finished first, or killed between the rename and the exit (a loaded machine
            # runs slower than the timed first run): a complete new recording, never half
            assert _entities(target) == complete, "the recording changed and is not complete"
            previous = _digest(target)
            continue
        _only_final_or_temporaries(tmp_path, target)  # killed before the rename: intact
