"""Computing runs one or two at a time on one worker pool, with a deadline, a budget per run,
and Ctrl-C.

One ``WorkerPool`` serves every run, so each worker opens its sessions once. Without a
deadline or budget two runs go at once: the next run's units queue behind the running one's,
so the workers never idle at a run's last unit. A deadline or budget ends the whole pool's
running units (``LocalEngine``), so those runs go one by one. Units go out interleaved over
the sequences (segment 0 of each, then 1, ...), so a run stopped early covers every sequence
alike. Ctrl-C ends the workers; the runs' threads then end too.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, TypeVar

from ffinit_core.eval.engine import LocalEngine, WorkerPool

R = TypeVar("R")


def interleaved(unit: Any) -> tuple:
    """Sort key of the runner's units: segment 0 of every sequence, then 1, ..."""
    return (unit.segment.index, unit.seq)


def runs_at_once(jobs: int, deadline: float | None, budget_min: float | None) -> int:
    """2 with a pool and neither deadline nor budget (module doc), else 1."""
    return 2 if jobs > 1 and deadline is None and budget_min is None else 1


def run_all(
    runs: Iterable[R],
    work: Callable[[R, LocalEngine], None],
    jobs: int,
    deadline: float | None = None,
    budget_min: float | None = None,
    name: Callable[[R], str] = lambda r: r.name,
    order: Callable[[Any], Any] | None = interleaved,
) -> None:
    """``work(run, engine)`` for every run (``runs_at_once`` of them at a time), each on its
    own engine over the shared pool: ``deadline`` (``time.time()`` seconds) and, per run,
    ``budget_min`` minutes from its start. A run not started by the deadline is skipped."""
    with WorkerPool(jobs) as pool:

        def one(run: R) -> None:
            engine = LocalEngine(pool=pool, deadline=deadline, order=order)
            if engine.late():
                print(f"[reproduce] deadline passed: {name(run)} not run", flush=True)
                return
            if budget_min is not None:
                end = time.time() + 60.0 * budget_min
                engine.deadline = end if deadline is None else min(deadline, end)
            work(run, engine)

        threads = ThreadPoolExecutor(runs_at_once(jobs, deadline, budget_min),
                                     thread_name_prefix="run")  # fmt: skip
        try:
            list(threads.map(one, runs))
        except BaseException:  # Ctrl-C: end the workers, so the runs' threads end too
            pool.interrupt()
            raise
        finally:
            threads.shutdown(wait=True, cancel_futures=True)
