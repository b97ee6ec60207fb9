"""Ctrl-C during benchmarks/reproduce_paper.py's runs (benchmarks/reproduce/schedule.py): two
runs at once on one pool of two spawned workers, each unit a one-minute nap. A real SIGINT,
to the owner alone (the interrupt must end the workers itself) or to its process group (as a
terminal's Ctrl-C), ends the owner with KeyboardInterrupt long before a unit could finish,
and both workers with it; sent to the owner alone, no further unit starts."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from test_session_pool import _gone

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
NAP_S = 60.0


def report_and_nap(seconds: float) -> float:
    """A unit: prints its worker's pid, then sleeps."""
    print(os.getpid(), flush=True)
    time.sleep(seconds)
    return seconds


OWNER = """
import sys
sys.path[:0] = [{tests!r}, {root!r}, {bench!r}]
from reproduce.schedule import run_all
from test_reproduce_interrupt import report_and_nap

def work(run, engine):
    for _ in engine.map(report_and_nap, [{nap}] * 2):
        pass

if __name__ == "__main__":
    run_all(["a", "b"], work, jobs=2, name=str, order=None)
"""


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
@pytest.mark.parametrize("to", ["owner", "group"])
def test_ctrl_c_ends_both_runs_and_the_workers(tmp_path, to):
    script = tmp_path / "owner.py"
    script.write_text(textwrap.dedent(OWNER.format(
        tests=str(TESTS), root=str(ROOT), bench=str(ROOT / "benchmarks"), nap=NAP_S)))  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    owner = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, env=env,
                             start_new_session=True)  # fmt: skip
    try:
        pids = [int(owner.stdout.readline()) for _ in range(2)]  # both workers are busy
        if to == "owner":
            owner.send_signal(signal.SIGINT)
        else:
            os.killpg(owner.pid, signal.SIGINT)
        out, err = owner.communicate(timeout=NAP_S / 2)
        assert "KeyboardInterrupt" in err, err[-2000:]
        assert all(_gone(p) for p in pids), [p for p in pids if not _gone(p)]
        if to == "owner":
            assert out.split() == [], out  # no unit of either run started after the interrupt
    finally:
        if owner.poll() is None:
            os.killpg(owner.pid, signal.SIGKILL)
            owner.wait()
