"""The session pool (ffinit_core.session_pool): a task that raises or kills its worker is that
task's failure, the pool restarts the worker and goes on, and no worker outlives the process
that owns the pool (killed with SIGKILL, or exiting without closing it)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from ffinit_core.session_pool import SessionPool, SessionSpec, WorkerFailure, resolve_jobs

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent


# tasks (module level: the workers import them by name)
def pid_of(session, _task):
    """The worker's pid and whether it has its session."""
    return os.getpid(), session is not None


def nap(_session, seconds: float) -> float:
    time.sleep(seconds)
    return seconds


def boom(_session, task):
    if task == "raise":
        raise ValueError("a substitution that raises")
    if task == "exit":
        os._exit(7)
    return task


def test_a_raising_task_is_its_failure_and_the_worker_goes_on():
    with SessionPool(SessionSpec(None), 2) as pool:
        out = pool.run(boom, [1, "raise", 3])
        assert out[0] == 1 and out[2] == 3
        assert isinstance(out[1], WorkerFailure) and out[1].kind == "ValueError"
        assert "raises" in out[1].message
        assert pool.restarts == 0


def test_a_dying_worker_is_its_task_failure_and_is_restarted():
    with SessionPool(SessionSpec(None), 2) as pool:
        pool.run(pid_of, [0, 0])
        before = set(pool.pids())
        out = pool.run(boom, ["exit", 2, 3, "exit", 5])
        assert [isinstance(x, WorkerFailure) for x in out] == [True, False, False, True, False]
        assert out[0].kind == "WorkerDied" and "exit code 7" in out[0].message
        assert out[1:3] == [2, 3] and out[4] == 5
        assert pool.restarts == 2
        after = pool.run(pid_of, [0, 0, 0, 0])
        assert all(has for _, has in after)  # the new workers built their sessions
        # which worker takes which task is the scheduler's: both exits may hit one worker and
        # its replacement, so at least one of the two first workers is gone, not both
        now = set(pool.pids())
        assert len(now) == 2 and len(before) == 2 and now - before
        assert {p for p, _ in after} <= now
        for pid in now:
            os.kill(pid, 0)  # alive (raises otherwise)


def test_jobs_must_be_positive():
    from ffinit_core.errors import ConfigError

    assert resolve_jobs(None) == len(os.sched_getaffinity(0))
    with pytest.raises(ConfigError, match="jobs"):
        resolve_jobs(0)


def _gone(pid: int) -> bool:
    """No such process, or a zombie waiting for a reaper (it runs no more)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return True
    return state in ("Z", "X")


def _ppid(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])


OWNER = """
import sys, time
sys.path[:0] = [{tests!r}, {root!r}]
from ffinit_core.session_pool import SessionPool, SessionSpec
from test_session_pool import nap

if __name__ == "__main__":
    pool = SessionPool(SessionSpec(None), 2)
    pool.run(nap, [0.0, 0.0])
    print(" ".join(map(str, pool.pids())), flush=True)
    if sys.argv[1] == "busy":
        pool.run(nap, [60.0])  # one worker busy for a minute, the other idle: killed meanwhile
"""


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
@pytest.mark.parametrize("how", ["killed", "exits"])
def test_no_worker_outlives_its_owner(tmp_path, how):
    """killed: the owner is SIGKILLed while one worker runs a task (no cleanup code runs);
    exits: the owner returns from main without closing the pool. Within 10 s every worker
    (and the fork server) is gone."""
    script = tmp_path / "owner.py"
    script.write_text(textwrap.dedent(OWNER.format(tests=str(TESTS), root=str(ROOT))))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    mode = "busy" if how == "killed" else "exit"
    owner = subprocess.Popen([sys.executable, str(script), mode], stdout=subprocess.PIPE,
                             text=True, env=env)  # fmt: skip
    try:
        pids = [int(p) for p in owner.stdout.readline().split()]
        assert len(pids) == 2, pids
        parents = {_ppid(p) for p in pids} - {owner.pid}  # the fork server
        if how == "killed":
            time.sleep(0.5)  # the long task has reached its worker
            assert not any(_gone(p) for p in pids)
            owner.send_signal(signal.SIGKILL)
        owner.wait(30)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not all(_gone(p) for p in pids + list(parents)):
            time.sleep(0.1)
        assert all(_gone(p) for p in pids), [p for p in pids if not _gone(p)]
        assert all(_gone(p) for p in parents)
    finally:
        if owner.poll() is None:
            owner.kill()


def report_and_nap(seconds: float) -> float:
    """A unit of work for LocalEngine: prints its worker's pid, then sleeps."""
    print(os.getpid(), flush=True)
    time.sleep(seconds)
    return seconds


ENGINE_OWNER = """
import sys
sys.path[:0] = [{tests!r}, {root!r}]
from ffinit_core.eval.engine import LocalEngine
from test_session_pool import report_and_nap

if __name__ == "__main__":
    for _ in LocalEngine(2).map(report_and_nap, [60.0, 60.0]):
        pass
"""


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
def test_no_evaluation_worker_outlives_a_killed_run(tmp_path):
    """ffinit-eval's LocalEngine pool (spawned workers): when the run is SIGKILLed while both
    workers are busy, the workers end too (PR_SET_PDEATHSIG and the owner watch), within 10 s
    instead of finishing their minute-long units as orphans."""
    script = tmp_path / "engine_owner.py"
    script.write_text(textwrap.dedent(ENGINE_OWNER.format(tests=str(TESTS), root=str(ROOT))))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    owner = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True,
                             env=env)  # fmt: skip
    try:
        pids = [int(owner.stdout.readline()) for _ in range(2)]  # both units have started
        assert all(_ppid(p) == owner.pid for p in pids)
        owner.send_signal(signal.SIGKILL)
        owner.wait(30)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not all(_gone(p) for p in pids):
            time.sleep(0.1)
        assert all(_gone(p) for p in pids), [p for p in pids if not _gone(p)]
    finally:
        if owner.poll() is None:
            owner.kill()
