"""kill -9 of a real ``ffinit-eval`` process at 14 points, then a resume: the outputs are the
bytes of an uninterrupted run.

The process is the CLI's ``main`` (argument parsing, runner, attempts.csv store, tables,
figures) with one substitution: the attempts come from a scripted source
(deterministic outcomes with fixed timings), so an uninterrupted run is the truth byte for
byte, and a run takes seconds. The kill points:

- ``attempt:N``: SIGKILL to itself inside the N-th attempt (4 points spread over the run);
- ``append:N``: inside the N-th append to attempts.csv, after half of its rows were written
  and flushed (a torn write, 2 points);
- ``replace:<name>:N``: just before the N-th rename of an atomic write onto ``name``: the
  final rewrite of attempts.csv, segments.csv, summary.md, two figures, run.json (6 points;
  the temporary file is complete, the target not yet replaced);
- ``wall``: SIGKILL from outside at a random moment of the protocol (2 points): a delay
  drawn between 0 and the reference run's time from its first attempt to its exit, counted
  from the first attempt (the runner marks it); a kill that finds the run already ended is
  drawn again with half the delay, and the kill must land (the run ends by SIGKILL).

After every kill: each named output present is either the reference's bytes or (attempts.csv)
complete units plus at most one torn line. After the resume: every named output equals the
reference's and no temporary file is left.
"""

from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ffinit_core.eval.store import complete_units, read_attempts

ROOT = Path(__file__).resolve().parents[1]

RUNNER = r"""
import os, signal, sys, time
import numpy as np
import ffinit_core.eval.source as source_mod
import ffinit_core.eval.store as store
from ffinit_core.init.records import Failure, InitResult

NS, FRAME_NS, T0 = 1_000_000_000, 50_000_000, 1_000 * 1_000_000_000
kind, _, rest = os.environ.get("KILL_AT", "").partition(":")
counts = {}

def tick(what):
    counts[what] = counts.get(what, 0) + 1
    return counts[what]

def die():
    os.kill(os.getpid(), signal.SIGKILL)

class Scripted:
    # 24.05 s at 20 Hz, segments of 2 s: 12 units; ff succeeds at once, sc after 3 failures.
    def __init__(self, model="stub", overrides=None, data_root=None, cache_dir=None):
        self.model, self.overrides = "stub", {}
    def register(self, seq): return seq
    def sequence(self, label): return None
    def window_s(self, seq): return 0.5
    def frame_times(self, seq): return T0 + FRAME_NS * np.arange(482, dtype=np.int64)
    def params(self): return {"source": "scripted"}
    def attempt_fn(self, seq, method, observers=()):
        def attempt(t_new):
            if tick("any") == 1 and os.environ.get("FIRST_ATTEMPT_MARK"):
                open(os.environ["FIRST_ATTEMPT_MARK"], "w").close()
            if kind == "attempt" and tick("attempt") == int(rest):
                die()
            time.sleep(0.01)
            rel = t_new - T0
            seg = int(rel // (2 * NS))
            k = int((rel - seg * 2 * NS - NS // 2) // FRAME_NS)
            ok = method == "ff" or k >= 3
            cat = "" if ok else ["obs", "obs", "lin"][min(k, 2)]
            failure = None if ok else Failure(cat, cat + ".scripted", cat + " failure", 1.0, 2.0)
            errors = {"gravity_deg_linear": 1.0 + seg, "gravity_deg_refined": 0.5 + seg,
                      "scale_pct_linear": -4.0, "scale_pct_refined": 2.0} if ok else {}
            return InitResult(seq=seq, t_new_ns=t_new, t_new_s=(t_new - T0) / NS,
                              method=method, model="stub", success=ok, failure=failure,
                              errors=errors, timing_ms={"linear": 2.0, "total": 5.0})
        return attempt

source_mod.PipelineSource = Scripted

if kind == "append":
    original = store.AttemptLog.append
    def append(self, records):
        if records and tick("append") == int(rest):
            text = store.rows_to_csv(records, header=False)
            with open(self.path, "a") as fh:
                fh.write(text[: len(text) // 2])
                fh.flush()
                os.fsync(fh.fileno())
            die()
        original(self, records)
    store.AttemptLog.append = append

if kind == "replace":
    name, _, n = rest.partition(":")
    real_replace = os.replace
    def replace(src, dst):
        if os.path.basename(dst) == name and tick(name) == int(n):
            die()
        real_replace(src, dst)
    os.replace = replace

from app import cli_eval
sys.exit(cli_eval.main(sys.argv[1:]))
"""

ARGS = ["--seq", "scripted", "--methods", "ff,sc", "--segment", "2", "--no-progress"]
POINTS = [
    "attempt:3", "attempt:19", "attempt:33", "attempt:50",
    "append:1", "append:7",
    "replace:attempts.csv:2", "replace:segments.csv:1", "replace:summary.md:1",
    "replace:t_tot.png:1", "replace:errors.png:1", "replace:run.json:1",
]  # fmt: skip


def _run(out: Path, kill_at: str = "", wall_s: float | None = None) -> tuple[int, float]:
    """(exit code, seconds from the first attempt to the exit); wall_s: SIGKILL from outside
    that long after the first attempt."""
    mark = out.parent / f".{out.name}.first_attempt"
    mark.unlink(missing_ok=True)
    env = {**os.environ, "KILL_AT": kill_at, "PYTHONPATH": str(ROOT),
           "FIRST_ATTEMPT_MARK": str(mark)}  # fmt: skip
    proc = subprocess.Popen(
        [sys.executable, "-c", RUNNER, *ARGS, "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env=env,
        cwd=ROOT,
    )
    while not mark.exists() and proc.poll() is None:
        time.sleep(0.005)
    first = time.monotonic()
    if wall_s is not None and mark.exists():
        try:
            proc.wait(timeout=wall_s)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGKILL)
    _, err = proc.communicate(timeout=300)
    span = time.monotonic() - first
    assert b"Traceback" not in err, err.decode()[-2000:]
    return proc.returncode, span


def _named_outputs(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and not p.name.startswith(".")
    }


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> tuple[dict[str, bytes], float]:
    """The uninterrupted run's outputs, and its seconds from the first attempt to the exit."""
    out = tmp_path_factory.mktemp("ref") / "out"
    code, span = _run(out)
    assert code == 0
    files = _named_outputs(out)
    # 12 segments x 2 methods, ff 1 attempt and sc 4 per segment
    assert len(complete_units(read_attempts(out / "attempts.csv"))) == 24
    assert len(read_attempts(out / "attempts.csv")) == 12 * 5
    return files, span


def _wall_kill(out: Path, span: float) -> str:
    """SIGKILL from outside at a random moment after the first attempt (see the module doc);
    the name of the moment that landed."""
    delay = random.uniform(0.0, span)
    for _ in range(5):
        code, _ = _run(out, wall_s=delay)
        if code == -signal.SIGKILL:
            return f"wall:{delay:.3f}s"
        assert code == 0
        shutil.rmtree(out)  # the run ended first: complete outputs; again, sooner
        delay /= 2
    pytest.fail(f"no kill landed before the run ended (last delay {delay:.3f} s of {span:.2f})")


def _check_after_kill(out: Path, ref: dict[str, bytes]) -> None:
    for name, data in _named_outputs(out).items():
        if name == "attempts.csv":
            # rows of complete units are rows of the reference; at most a torn last line
            assert data.split(b"\n", 1)[0] == ref[name].split(b"\n", 1)[0]
            ref_lines = set(ref[name].splitlines())
            for recs in complete_units(read_attempts(out / name)).values():
                assert all(r.attempt < r.attempts_in_segment for r in recs)
            whole = data[: data.rfind(b"\n") + 1].splitlines()[1:]
            kept = [ln for ln in whole if ln in ref_lines]
            assert len(kept) >= len(whole) - 1, "more than one torn row"
        else:
            assert data == ref[name], f"{name} after the kill is not the reference's"


@pytest.mark.slow
@pytest.mark.parametrize("point", POINTS + ["wall", "wall"])
def test_kill_9_then_resume_gives_the_uninterrupted_outputs(point, reference, tmp_path):
    ref, span = reference
    out = tmp_path / "out"
    if point == "wall":  # a random moment of the run, from outside (printed if it fails)
        point = _wall_kill(out, span)
    else:
        code, _ = _run(out, kill_at=point)
        assert code == -signal.SIGKILL, f"{point}: the kill point was not reached ({code})"
    _check_after_kill(out, ref)
    assert _run(out)[0] == 0, point  # the resume: the same command
    assert _named_outputs(out) == ref, point
    left = [p.name for p in out.rglob(".*")]
    assert not left, f"temporary files left after the resume: {left}"


@pytest.mark.slow
def test_three_kills_in_a_row_then_resume(reference, tmp_path):
    """Interrupted again while resuming: each run adds finished units, the last one ends it."""
    ref, _ = reference
    out = tmp_path / "out"
    for point in ("attempt:10", "attempt:10", "replace:attempts.csv:2"):
        assert _run(out, kill_at=point)[0] == -signal.SIGKILL
        _check_after_kill(out, ref)
    assert _run(out)[0] == 0
    assert _named_outputs(out) == ref


def test_kill_points_are_reached_at_the_stated_moments(tmp_path):
    """The final rewrite is the second rename onto attempts.csv (the first is the clean start):
    killed there, attempts.csv still holds the appended rows, in completion order."""
    out = tmp_path / "out"
    assert _run(out, kill_at="replace:attempts.csv:2")[0] == -signal.SIGKILL
    recs = read_attempts(out / "attempts.csv")
    assert len(complete_units(recs)) == 24 and not (out / "summary.md").exists()
    assert [p.name for p in out.glob(".attempts.csv.*")]  # the complete temporary, not renamed
