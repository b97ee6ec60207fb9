"""A small persistent pool of worker processes, each holding its own InitializerSession.

Why processes: the frame cache, the emulator and the window memo are not thread-safe, so the
independent attempts of one explanation (``ffinit_core.explain``) run side by side only in
processes of their own. Each worker builds its session once from a ``SessionSpec`` (the
sequence, pickled once per worker start, and the model factory), keeps it across tasks (its
models, prediction memo and window memo are the session's own, bounded ones), and runs
``fn(session, task)`` for the tasks it is sent. Only plain data crosses: the task and the
result are pickled; ``fn`` is a module-level function (pickled by reference).

Start method: ``forkserver`` (else ``spawn``), never ``fork``: the app has threads (viser,
its worker), and a threaded process must not be forked. A worker that dies (a crash, a
signal, ``os._exit``) turns its task into a ``WorkerFailure`` and is restarted; an exception
raised by ``fn`` comes back as a WorkerFailure too: ``run`` never raises for a task.

No worker outlives the process that owns the pool: a thread in each worker watches the owner
and ends the worker when it dies, the kernel kills a worker whose parent dies
(``PR_SET_PDEATHSIG``, as app/cli_viz.py does for the Rerun child), an idle worker also ends
on the EOF of its pipe, and ``close`` (also at interpreter exit) stops every worker.

Like every spawn / forkserver pool, a worker imports the owner's ``__main__`` module: a
script that explains in parallel needs ``if __name__ == "__main__":``.
"""

from __future__ import annotations

import atexit
import logging
import multiprocessing as mp
import os
import pickle
import select
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from multiprocessing.connection import wait
from typing import Any

from ffinit_core.errors import ConfigError
from ffinit_core.pipeline import initialize as pipeline_initialize
from ffinit_core.session import InitializerSession

log = logging.getLogger(__name__)

#: prctl option: the signal the kernel sends this process when its parent dies (Linux).
PR_SET_PDEATHSIG = 1
#: Seconds between two looks at the owner where pidfd_open is missing.
OWNER_POLL_S = 0.5
#: Seconds a dead worker's exit code is waited for (it names the death in the failure).
REAP_WAIT_S = 5.0
#: Seconds close() waits for a worker to stop by itself before it is killed.
CLOSE_WAIT_S = 2.0


def default_jobs() -> int:
    """The cores this process may run on (``os.sched_getaffinity``, else ``os.cpu_count``)."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except (AttributeError, OSError):
        return max(os.cpu_count() or 1, 1)


def resolve_jobs(jobs: int | None) -> int:
    """jobs None -> the cores; otherwise at least 1 (a ConfigError names the parameter)."""
    if jobs is None:
        return default_jobs()
    if int(jobs) < 1:
        raise ConfigError("jobs", jobs, "at least 1 (1: in this process; default: the cores)")
    return int(jobs)


@dataclass
class SessionSpec:
    """What a worker needs to build the same session: the sequence object itself (pickled
    once per worker start: 1-3 MB for room1), the model factory (None: the default one;
    otherwise a picklable callable), the prediction cache and memo size. The worker's session
    answers attempts that carry their config: the base options do not travel."""

    sequence: Any
    make_model: Callable[..., Any] | None = None
    cache_dir: str | None = None
    memo_size: int = 4
    charge_memo_hits: bool = False

    @classmethod
    def of(cls, session: InitializerSession) -> SessionSpec | str:
        """The spec of a session, or why its attempts cannot run in another process (an
        attempt function or a model factory that does not pickle)."""
        if session._initialize is not pipeline_initialize:
            return "the session runs a constructed attempt function"
        spec = cls(session.sequence, session._make_model, session.cache_dir,
                   session.memo_size, session.charge_memo_hits)  # fmt: skip
        if spec.make_model is not None:
            try:
                pickle.dumps(spec.make_model)
            except Exception as exc:  # noqa: BLE001 - a closure, a lambda, a live object
                return f"its model factory does not pickle ({type(exc).__name__}: {exc})"
        return spec

    def same(self, other: SessionSpec) -> bool:
        """The same session (the same sequence object, factory and caches)."""
        return (self.sequence is other.sequence and self.make_model is other.make_model
                and (self.cache_dir, self.memo_size, self.charge_memo_hits)
                == (other.cache_dir, other.memo_size, other.charge_memo_hits))  # fmt: skip

    def build(self) -> InitializerSession:
        return InitializerSession(
            self.sequence, cache_dir=self.cache_dir, make_model=self.make_model,
            memo_size=self.memo_size, charge_memo_hits=self.charge_memo_hits,
        )  # fmt: skip


@dataclass
class WorkerFailure:
    """A task that gave no result: ``fn`` raised (``kind`` the exception's type name) or its
    worker died (``kind`` = "WorkerDied")."""

    kind: str
    message: str


# ---------------------------------------------------------------------- worker side
def die_with_owner(owner_pid: int) -> None:
    """End this worker when the owner dies, however hard (kill -9, a test failing mid-way).

    The kernel SIGKILLs it when its parent dies (``PR_SET_PDEATHSIG``): the owner with spawn,
    the fork server with forkserver. But the fork server only exits once every worker has
    closed its copy of the server's "alive" pipe, so a worker busy with a task would keep it
    (and itself) alive: a daemon thread also watches the owner (a pidfd, readable when the
    owner exits; else a poll every half second) and ends the worker at once. Also the
    initializer of the evaluation's process pools (eval.engine, reproduce_paper)."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the watch below still ends it
        pass
    try:
        fd: int | None = os.pidfd_open(owner_pid)
    except ProcessLookupError:
        os._exit(1)  # already gone
    except (AttributeError, OSError):
        fd = None

    def watch() -> None:
        if fd is not None:
            select.select([fd], [], [])
        else:
            while True:
                time.sleep(OWNER_POLL_S)
                try:
                    os.kill(owner_pid, 0)
                except ProcessLookupError:
                    break
                except PermissionError:
                    pass
        os._exit(1)

    threading.Thread(target=watch, name="ffinit-owner-watch", daemon=True).start()


def _worker_main(conn: Any, spec: SessionSpec, owner_pid: int) -> None:
    """Build the session, then answer (fn, task) messages until None or EOF."""
    die_with_owner(owner_pid)
    try:
        session: InitializerSession | BaseException = spec.build()
    except Exception as exc:  # noqa: BLE001 - every task reports it
        session = exc
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return  # the owner is gone
        if msg is None:
            return
        fn, task = msg
        try:
            if isinstance(session, BaseException):
                raise session
            reply: tuple = ("ok", fn(session, task))
        except Exception as exc:  # noqa: BLE001 - the task's failure, not the worker's
            log.debug("a pool task raised", exc_info=True)
            reply = ("error", type(exc).__name__, str(exc) or repr(exc))
        try:
            conn.send(reply)
        except (EOFError, OSError):
            return
        except Exception as exc:  # noqa: BLE001 - a result that does not pickle
            conn.send(("error", type(exc).__name__, f"its result does not pickle: {exc}"))


# ---------------------------------------------------------------------- owner side
@dataclass
class _Worker:
    process: Any
    conn: Any
    task: int | None = None  # index of the task it runs
    started: int = field(default=0)


class SessionPool:
    """``jobs`` worker processes on one SessionSpec (module doc). ``run`` is serialized by a
    lock: one caller's tasks at a time (the app's worker thread, a CLI)."""

    def __init__(self, spec: SessionSpec, jobs: int):
        self.spec = spec
        self.jobs = resolve_jobs(jobs)
        methods = mp.get_all_start_methods()
        self.ctx = mp.get_context("forkserver" if "forkserver" in methods else "spawn")
        self.restarts = 0  # workers started again after one died
        self.tasks_run = 0
        self._lock = threading.Lock()
        self._workers: list[_Worker] = []
        self._closed = False
        atexit.register(self.close)

    def _start(self) -> _Worker:
        here, there = self.ctx.Pipe(duplex=True)
        proc = self.ctx.Process(
            target=_worker_main, args=(there, self.spec, os.getpid()), daemon=True,
            name="ffinit-session-worker",
        )  # fmt: skip
        proc.start()
        there.close()
        return _Worker(proc, here)

    def pids(self) -> list[int]:
        """The worker processes' ids (started on the first run)."""
        return [w.process.pid for w in self._workers]

    def _preload(self, fn: Callable[[Any, Any], Any]) -> None:
        """Before the first worker starts: the fork server imports this module (the session,
        the pipeline) and fn's, when fn is of this package (a test's or a script's module is
        the worker's to import), once, so a (re)started worker forks with them loaded. It
        has no effect once the process's fork server runs."""
        if self._workers or self.ctx.get_start_method() != "forkserver":
            return
        package = __name__.partition(".")[0]
        mods = [__name__] + [fn.__module__] * fn.__module__.startswith(f"{package}.")
        self.ctx.set_forkserver_preload(mods)

    def _ensure(self) -> None:
        while len(self._workers) < self.jobs:
            self._workers.append(self._start())

    def _replace(self, w: _Worker) -> _Worker:
        """A dead worker's slot gets a new worker (its process reaped first)."""
        self._stop(w, wait_s=0.0)
        self.restarts += 1
        new = self._start()
        self._workers[self._workers.index(w)] = new
        return new

    def run(self, fn: Callable[[Any, Any], Any], tasks: Sequence[Any]) -> list[Any]:
        """fn(session, task) for every task, in the workers; the results in task order (a
        WorkerFailure for a task that raised or whose worker died). Never raises for a task."""
        if self._closed:
            raise RuntimeError("the session pool is closed")
        with self._lock:
            self._preload(fn)
            self._ensure()
            results: list[Any] = [None] * len(tasks)
            todo = deque(range(len(tasks)))
            while todo or any(w.task is not None for w in self._workers):
                for w in list(self._workers):
                    if w.task is None and todo:
                        self._send(w, fn, tasks, todo, results)
                busy = [w for w in self._workers if w.task is not None]
                if not busy:
                    continue
                ready = set(wait([w.conn for w in busy] + [w.process.sentinel for w in busy]))
                for w in busy:
                    if w.conn in ready or w.process.sentinel in ready:
                        self._collect(w, results)
            self.tasks_run += len(tasks)
            return results

    def _send(self, w: _Worker, fn: Any, tasks: Sequence[Any], todo: deque, results: list):
        i = todo.popleft()
        try:
            w.conn.send((fn, tasks[i]))
        except (BrokenPipeError, EOFError, ConnectionResetError, OSError):
            w = self._replace(w)  # it died while idle: the task goes to its successor
            try:
                w.conn.send((fn, tasks[i]))
            except Exception as exc:  # noqa: BLE001 - a worker that cannot even start
                results[i] = WorkerFailure("WorkerDied", f"no worker could take it: {exc}")
                return
        except Exception as exc:  # noqa: BLE001 - a task that does not pickle
            results[i] = WorkerFailure(type(exc).__name__, f"the task does not pickle: {exc}")
            return
        w.task = i

    def _collect(self, w: _Worker, results: list) -> None:
        i, w.task = w.task, None
        try:
            if w.conn.poll():
                reply = w.conn.recv()
                results[i] = reply[1] if reply[0] == "ok" else WorkerFailure(*reply[1:])
                return
        except (EOFError, OSError):
            pass
        # its pipe is closed: the process is gone or going; with forkserver the exit code
        # comes from the server once it has reaped the child (slow on a loaded machine)
        w.process.join(REAP_WAIT_S)
        code = w.process.exitcode
        results[i] = WorkerFailure(
            "WorkerDied", f"its worker process died (exit code {code}) and was restarted"
        )
        log.warning("a session worker died (exit code %s); restarting it", code)
        self._replace(w)

    @staticmethod
    def _stop(w: _Worker, wait_s: float = CLOSE_WAIT_S) -> None:
        try:
            if w.process.is_alive():
                w.conn.send(None)
        except Exception:  # noqa: BLE001 - already gone
            pass
        w.process.join(wait_s)
        if w.process.is_alive():
            w.process.kill()
            w.process.join(1.0)
        try:
            w.conn.close()
        except OSError:
            pass

    def close(self) -> None:
        """Stop every worker (idempotent; also registered at interpreter exit)."""
        if self._closed:
            return
        self._closed = True
        with self._lock:
            for w in self._workers:
                self._stop(w)
            self._workers = []
        atexit.unregister(self.close)

    def __enter__(self) -> SessionPool:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


# ---------------------------------------------------------------------- the shared pool
_SHARED: SessionPool | None = None
_SHARED_LOCK = threading.Lock()


def shared_pool(spec: SessionSpec, jobs: int) -> SessionPool:
    """The process's one pool for this spec and worker count, reused across calls (worker
    start-up and sequence loading paid once); another spec or count replaces it."""
    global _SHARED
    with _SHARED_LOCK:
        pool = _SHARED
        if pool is not None and not pool._closed and pool.jobs == jobs and pool.spec.same(spec):
            return pool
        if pool is not None:
            pool.close()
        _SHARED = SessionPool(spec, jobs)
        return _SHARED


def close_shared_pool() -> None:
    global _SHARED
    with _SHARED_LOCK:
        if _SHARED is not None:
            _SHARED.close()
            _SHARED = None


__all__ = [
    "SessionPool",
    "SessionSpec",
    "WorkerFailure",
    "close_shared_pool",
    "default_jobs",
    "resolve_jobs",
    "shared_pool",
]
