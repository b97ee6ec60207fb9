"""Where the work runs: this process, a local process pool, or a Ray cluster (DESIGN §11).

An engine maps a picklable ``work(unit) -> result`` over units and yields ``(unit, result)``
as each finishes (completion order; the runner rewrites its outputs in canonical order, so the
order never shows). An engine never writes outputs: the caller, on the driver, is the only
writer, so resuming and atomic writes do not depend on the engine, and a run started with one
engine resumes with the other. ``map_actors(factory, items)`` is the stateful variant:
``factory()`` builds one worker per worker process (a model loaded once, on its own GPU), and
the workers take items from a queue (``ffinit-predict``'s model actors).

- ``LocalEngine(jobs)``: jobs = 1 runs here; jobs > 1 a spawned process pool (each process
  opens its sessions once: ``source.PipelineSource`` keeps them in a module-level cache), one
  per map, or a ``WorkerPool`` kept across maps and shared by engines (``pool=``; maps from
  several threads at once). ``deadline``: no unit starts past it, the running ones are
  ended and ``Deadline`` is raised; ``order``: the order units go out in.
- ``RayEngine(address, jobs, max_retries)``: one Ray task per unit (1 CPU each; a worker
  process keeps its sessions across tasks the same way), at most ``jobs`` in flight (default:
  all, Ray queues them). A task whose worker dies (killed, out of memory, node lost) is
  retried by Ray up to ``max_retries`` times; an exception raised by ``work`` is not retried
  and reaches the caller as itself. Interrupting the caller cancels every task not finished.

ray is imported here only, and only when a RayEngine connects: the core runs without it.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from multiprocessing import get_context
from typing import Any, Protocol, TypeVar

from ffinit_core.errors import ConfigError, FFInitError
from ffinit_core.session_pool import die_with_owner

U = TypeVar("U")
R = TypeVar("R")

#: What to install for ``--engine ray``.
RAY_EXTRA = 'pip install "ffinit[cluster]"'
#: Seconds between two looks at the cluster's nodes for the progress bar.
DESCRIBE_EVERY_S = 5.0
#: how long an interrupted map keeps cancelling the tasks that have not ended (s)
CANCEL_WAIT_S = 5.0
#: Longest wait of a pooled map between two looks at its deadline and its pool's interrupt (s).
POLL_S = 1.0


class ClusterError(FFInitError):
    """Work lost on the cluster beyond its retries (finished units are kept: rerun)."""


class Deadline(Exception):
    """A LocalEngine's deadline passed: no unit was started after it and the running ones
    were ended; the units yielded before are the caller's."""


class Engine(Protocol):
    """What the runner and ffinit-predict ask of an engine (module doc)."""

    def describe(self) -> str: ...

    def map(
        self, work: Callable[[U], R], units: Iterable[U], name: Callable[[U], str] = str
    ) -> Iterator[tuple[U, R]]: ...


def _call(work: Callable[[U], R], unit: U) -> R:
    """The body of every Ray task and pool job (module level: picklable by reference)."""
    return work(unit)


def _spawn_pool(jobs: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn"),
                               initializer=die_with_owner, initargs=(os.getpid(),))  # fmt: skip


class WorkerPool:
    """``jobs`` spawned processes kept across maps (each keeps the sessions it opened), for
    the LocalEngines given it, from any thread. Started at the first submit; ``stop()`` ends
    its processes (by id) and the next submit starts new ones; ``interrupt()`` stops it for
    good: every map on it then raises KeyboardInterrupt."""

    def __init__(self, jobs: int):
        if jobs < 1:
            raise ConfigError("jobs", jobs, "at least 1 worker process")
        self.jobs = int(jobs)
        self.interrupted = False
        self._pool: ProcessPoolExecutor | None = None
        self._lock = threading.Lock()

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def submit(self, work: Callable[[U], R], units: Iterable[U]) -> dict[Future, U]:
        """One job per unit (the pool started when it is not running)."""
        with self._lock:
            if self.interrupted:
                raise KeyboardInterrupt()
            if self._pool is None:
                self._pool = _spawn_pool(self.jobs)
            return {self._pool.submit(_call, work, u): u for u in units}

    def pids(self) -> set[int]:
        """The process ids of its workers (none before the first submit)."""
        with self._lock:
            procs = {} if self._pool is None else (getattr(self._pool, "_processes", None) or {})
            return set(procs)

    def _take(self) -> ProcessPoolExecutor | None:
        with self._lock:
            pool, self._pool = self._pool, None
        return pool

    def stop(self) -> None:
        """End the processes now, their jobs with them."""
        pool = self._take()
        if pool is None:
            return
        for proc in list((getattr(pool, "_processes", None) or {}).values()):
            proc.terminate()
        pool.shutdown(wait=True, cancel_futures=True)

    def interrupt(self) -> None:
        """Ctrl-C: end the processes and start no job again."""
        with self._lock:
            self.interrupted = True
        self.stop()

    def close(self) -> None:
        """Cancel the jobs not started, wait for the running ones."""
        pool = self._take()
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)


class LocalEngine:
    """This machine: in this process (jobs = 1) or a pool of ``jobs`` spawned processes, a
    new one per map or the ``pool`` given (then ``jobs`` is the pool's). ``deadline``
    (``time.time()`` seconds): past it no unit starts, the running ones are ended (the whole
    pool's) and the map raises ``Deadline``. ``order``: a sort key for the units."""

    def __init__(
        self,
        jobs: int = 1,
        *,
        pool: WorkerPool | None = None,
        deadline: float | None = None,
        order: Callable[[Any], Any] | None = None,
    ):
        if jobs < 1:
            raise ConfigError("jobs", jobs, "at least 1 worker process")
        self.jobs = int(jobs) if pool is None else pool.jobs
        self.pool = pool
        self.deadline = deadline
        self.order = order

    def __enter__(self) -> LocalEngine:
        return self

    def __exit__(self, *exc: Any) -> None:
        return None

    def describe(self) -> str:
        return "local" if self.jobs == 1 else f"local, {self.jobs} processes"

    def late(self) -> bool:
        """The deadline has passed."""
        return self.deadline is not None and time.time() > self.deadline

    def map(
        self, work: Callable[[U], R], units: Iterable[U], name: Callable[[U], str] = str
    ) -> Iterator[tuple[U, R]]:
        """``work`` over units, in this process or the pool (``name`` is for Ray's errors)."""
        units = list(units) if self.order is None else sorted(units, key=self.order)
        if self.jobs == 1 or (len(units) <= 1 and self.pool is None):
            for unit in units:
                if self.pool is not None and self.pool.interrupted:
                    raise KeyboardInterrupt()
                if self.late():
                    raise Deadline()
                yield unit, work(unit)
            return
        pool = self.pool or WorkerPool(self.jobs)
        try:
            yield from self._pooled(pool, work, units)
        finally:
            if pool is not self.pool:
                pool.close()

    def _pooled(
        self, pool: WorkerPool, work: Callable[[U], R], units: list[U]
    ) -> Iterator[tuple[U, R]]:
        pending = pool.submit(work, units)
        try:
            while pending:  # polled: another thread may interrupt the pool, and the jobs
                # it cancels then never count as done
                left = POLL_S if self.deadline is None else self.deadline - time.time()
                done, _ = wait(pending, timeout=min(POLL_S, max(0.0, left)),
                               return_when=FIRST_COMPLETED)  # fmt: skip
                for fut in done:
                    yield pending.pop(fut), fut.result()
                if pool.interrupted:
                    raise KeyboardInterrupt()
                if self.late() and pending:
                    pool.stop()
                    raise Deadline()
        finally:
            for fut in pending:
                fut.cancel()

    def map_actors(
        self, factory: Callable[[], Callable[[U], R]], items: Iterable[U]
    ) -> Iterator[tuple[U, R]]:
        """One worker, built here (once, when the first item comes), over every item."""
        worker = None
        for item in items:
            if worker is None:
                worker = factory()
            yield item, worker(item)


class _Holder:
    """A Ray actor's state: the worker ``factory()`` builds on the first item (so a worker
    that cannot be built reports its own exception, as a failed item, not a dead actor)."""

    def __init__(self, factory: Callable[[], Callable[[Any], Any]]):
        self.factory = factory
        self.worker: Callable[[Any], Any] | None = None

    def run(self, item: Any) -> Any:
        if self.worker is None:
            self.worker = self.factory()
        return self.worker(item)


def require_ray() -> Any:
    """The ray module, or a ConfigError saying what to install."""
    try:
        import ray
    except ImportError:
        raise ConfigError("engine", "ray", f"ray installed ({RAY_EXTRA})") from None
    return ray


class RayEngine:
    """A Ray cluster (module doc). ``address``: None starts a local Ray instance with
    ``jobs`` CPUs (all when None) and stops it at the end; ``"auto"`` joins the cluster this
    machine is a node of; ``"ray://HOST:10001"`` (Ray Client) or ``"HOST:6379"`` a remote one.
    An already connected process (``ray.init`` by the caller) is used as it is and left so.
    ``jobs``: at most this many tasks in flight (None: all). ``max_retries``: Ray's retries of
    a task (or restarts of an actor) whose worker died."""

    def __init__(self, address: str | None = None, jobs: int | None = None, max_retries: int = 3):
        if jobs is not None and jobs < 1:
            raise ConfigError("jobs", jobs, "at least 1 task in flight")
        if max_retries < 0:
            raise ConfigError("max-retries", max_retries, "a number of retries >= 0")
        self.address = address
        self.jobs = jobs
        self.max_retries = int(max_retries)
        self._ray: Any = None
        self._started = False
        self._described = (-1e9, "")

    # ------------------------------------------------------------------ connection
    def __enter__(self) -> RayEngine:
        self.connect()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def connect(self) -> Any:
        """The ray module, connected (idempotent)."""
        if self._ray is not None:
            return self._ray
        ray = require_ray()
        if not ray.is_initialized():
            kw: dict[str, Any] = {"include_dashboard": False, "logging_level": logging.WARNING}
            if self.address is None:  # a new instance, even beside a running `ray start`
                kw["address"], kw["num_cpus"] = "local", self.jobs
            else:
                kw["address"] = self.address
            try:
                ray.init(**kw)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise ConfigError(
                    "ray-address", self.address, f"a running Ray cluster ({_one_line(exc)})"
                ) from None
            self._started = True
        self._ray = ray
        return ray

    def close(self) -> None:
        """Disconnect, and stop the local instance when this engine started it."""
        if self._ray is not None and self._started:
            self._ray.shutdown()
        self._ray, self._started = None, False

    def resources(self) -> dict[str, float]:
        """The cluster's total resources (CPU, GPU, memory, ...)."""
        return dict(self.connect().cluster_resources())

    def describe(self) -> str:
        """``ray: 2 nodes, 8 CPU, 2 GPU`` (looked up at most every DESCRIBE_EVERY_S)."""
        now = time.monotonic()
        if now - self._described[0] >= DESCRIBE_EVERY_S:
            ray = self.connect()
            nodes = sum(1 for n in ray.nodes() if n.get("Alive"))
            res = ray.cluster_resources()
            text = f"ray: {nodes} node{'s' if nodes != 1 else ''}, {int(res.get('CPU', 0))} CPU"
            if res.get("GPU"):
                text += f", {int(res['GPU'])} GPU"
            self._described = (now, text)
        return self._described[1]

    # ------------------------------------------------------------------ tasks
    def map(
        self,
        work: Callable[[U], R],
        units: Iterable[U],
        name: Callable[[U], str] = str,
    ) -> Iterator[tuple[U, R]]:
        """One task per unit (1 CPU), ``work`` shipped once; see the module doc for faults."""
        ray = self.connect()
        task = ray.remote(_call).options(
            num_cpus=1, max_retries=self.max_retries, retry_exceptions=False, name="ffinit-unit"
        )
        work_ref = ray.put(work)
        queue = deque(units)
        limit = self.jobs or len(queue)
        pending: dict[Any, U] = {}
        try:
            while queue or pending:
                while queue and len(pending) < limit:
                    unit = queue.popleft()
                    pending[task.remote(work_ref, unit)] = unit
                (ref,), _ = ray.wait(list(pending), num_returns=1)
                unit = pending.pop(ref)
                yield unit, self._get(ref, name(unit))
        finally:  # interrupted, or a unit failed: nothing keeps running
            self._cancel(list(pending))

    def _cancel(self, refs: list[Any]) -> None:
        """Force-cancel the tasks, then again every 0.5 s those not ended, for up to
        CANCEL_WAIT_S. Seen once in the test suite (ray 2.61): a task cancelled while it
        waited in a worker's queue ("Cancelling a task that's not running" in the worker's
        log) left that worker busy with its CPU held for two more minutes; a cancel of a
        task that has started since kills its worker."""
        ray = self._ray
        deadline = time.monotonic() + CANCEL_WAIT_S
        while refs:
            for ref in refs:
                ray.cancel(ref, force=True)
            if time.monotonic() > deadline:
                return
            _, refs = ray.wait(refs, num_returns=len(refs), timeout=0.5)

    def _get(self, ref: Any, what: str) -> Any:
        ray = self._ray
        try:
            return ray.get(ref)
        except ray.exceptions.RayTaskError as exc:
            cause = getattr(exc, "cause", None)
            if isinstance(cause, Exception):
                raise cause from None  # work's own exception, as the local engine raises it
            raise ClusterError(f"{what}: {_one_line(exc)}") from None
        except ray.exceptions.RayError as exc:
            raise ClusterError(
                f"{what} was lost on the cluster after {self.max_retries} retries "
                f"({type(exc).__name__}: {_one_line(exc)}); finished work is kept, rerun to resume"
            ) from None

    # ------------------------------------------------------------------ actors
    def map_actors(
        self,
        factory: Callable[[], Callable[[U], R]],
        items: Iterable[U],
        workers: int | None = None,
        gpus_per_worker: float = 0.0,
        name: Callable[[U], str] = str,
    ) -> Iterator[tuple[U, R]]:
        """``workers`` actors (default: as many as the cluster holds), each with 1 CPU and
        ``gpus_per_worker`` GPUs (Ray sets CUDA_VISIBLE_DEVICES: each model on its own GPU),
        each building ``factory()`` once; items go from one queue to whichever is free. An
        actor whose process dies is restarted and its item retried (max_retries times)."""
        ray = self.connect()
        queue = deque(items)
        if not queue:
            return
        workers = self.actor_count(workers, gpus_per_worker)
        holder = ray.remote(_Holder).options(
            num_cpus=1,
            num_gpus=gpus_per_worker,
            max_restarts=self.max_retries,
            max_task_retries=self.max_retries,
        )
        actors = [holder.remote(factory) for _ in range(min(workers, len(queue)))]
        idle = list(actors)
        pending: dict[Any, tuple[Any, U]] = {}
        try:
            while queue or pending:
                while queue and idle:
                    actor, item = idle.pop(), queue.popleft()
                    pending[actor.run.remote(item)] = (actor, item)
                (ref,), _ = ray.wait(list(pending), num_returns=1)
                actor, item = pending.pop(ref)
                idle.append(actor)
                yield item, self._get(ref, name(item))
        finally:
            for actor in actors:  # ends their processes (and any item still running)
                ray.kill(actor)

    def actor_count(self, workers: int | None, gpus_per_worker: float) -> int:
        """``workers``, or as many actors as the cluster's CPUs (GPUs) hold; ConfigError when
        the cluster cannot hold one (an actor that can never be placed would wait forever)."""
        res = self.resources()
        if gpus_per_worker < 0:
            raise ConfigError("gpus-per-worker", gpus_per_worker, "a number of GPUs >= 0")
        if gpus_per_worker > 0:
            fits = int(res.get("GPU", 0) // gpus_per_worker)
            if fits < 1:
                raise ConfigError(
                    "gpus-per-worker",
                    gpus_per_worker,
                    f"at most the {res.get('GPU', 0):g} GPUs of the cluster (0: CPU workers)",
                )
        else:
            fits = int(res.get("CPU", 0))
        if workers is None:
            return max(1, fits)
        if not 1 <= workers <= max(1, fits):
            raise ConfigError("workers", workers, f"1 to {max(1, fits)} (what the cluster holds)")
        return int(workers)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= 300 else text[:297] + "..."
