"""LocalEngine's deadline, order and shared pool (ffinit_core.eval.engine), on real spawned
workers: past the deadline no unit starts and a map raises Deadline; a deadline that passes
while two one-minute units run ends both workers; two maps share one WorkerPool's workers."""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import pytest
from test_session_pool import _gone

from ffinit_core.eval.engine import Deadline, LocalEngine, WorkerPool


def pid_of(_unit: object) -> int:
    return os.getpid()


def nap_in(folder_and_seconds: tuple[str, float]) -> float:
    """A unit: writes its worker's pid into the folder, then sleeps."""
    folder, seconds = folder_and_seconds
    (Path(folder) / str(os.getpid())).write_text("")
    time.sleep(seconds)
    return seconds


def test_past_the_deadline_no_unit_runs():
    calls = []
    serial = LocalEngine(1, deadline=time.time() - 1.0)
    with pytest.raises(Deadline):
        for _ in serial.map(calls.append, [1, 2, 3]):
            pass
    assert calls == []
    got = []
    with WorkerPool(2) as pool:
        pooled = LocalEngine(pool=pool, deadline=time.time() - 1.0)
        with pytest.raises(Deadline):
            for unit_and_pid in pooled.map(pid_of, [1, 2, 3, 4]):
                got.append(unit_and_pid)
    assert got == []


def test_units_go_out_in_the_given_order():
    engine = LocalEngine(1, order=lambda u: (u % 3, u))
    assert [u for u, _ in engine.map(str, range(7))] == [0, 3, 6, 1, 4, 2, 5]


def test_two_maps_share_the_pools_workers():
    with WorkerPool(2) as pool:
        first = {r for _, r in LocalEngine(pool=pool).map(pid_of, range(6))}
        workers = pool.pids()
        second = {r for _, r in LocalEngine(pool=pool).map(pid_of, range(6))}
        assert len(workers) == 2 and os.getpid() not in workers
        assert first <= workers and second <= workers and pool.pids() == workers
    fresh = {r for _, r in LocalEngine(2).map(pid_of, range(6))}  # a pool of its own
    assert fresh and not fresh & workers


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
def test_a_deadline_passing_mid_run_ends_the_running_units(tmp_path):
    with WorkerPool(2) as pool:
        engine = LocalEngine(pool=pool)
        ended: list[BaseException] = []

        def consume() -> None:
            try:
                for _ in engine.map(nap_in, [(str(tmp_path), 60.0)] * 3):
                    pass
            except BaseException as exc:  # noqa: BLE001 - what ended the map is the result
                ended.append(exc)

        thread = threading.Thread(target=consume)
        thread.start()
        end = time.monotonic() + 60.0
        while len(list(tmp_path.iterdir())) < 2 and time.monotonic() < end:
            time.sleep(0.05)
        pids = [int(p.name) for p in tmp_path.iterdir()]
        assert len(pids) == 2  # both workers busy with a one-minute unit
        engine.deadline = time.time()  # passes now
        thread.join(30.0)
        assert not thread.is_alive() and len(ended) == 1 and isinstance(ended[0], Deadline)
        assert all(_gone(p) for p in pids), [p for p in pids if not _gone(p)]
        assert len(list(tmp_path.iterdir())) == 2  # the third unit never started
