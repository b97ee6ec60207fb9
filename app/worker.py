"""One worker thread that runs initialization attempts for the UI, latest request first.

viser callbacks run on a thread pool and must stay light: they only ``submit`` a Request.
The worker keeps just the newest pending request (stale ones are dropped and reported), so
dragging a slider never queues a backlog, and runs background steps (the sequence overview)
only while no request waits. ``run_request`` is what a request runs: one attempt of the
initializer session on one window, reported to the Rerun sink.
"""

from __future__ import annotations

import logging
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ffinit_core.init.records import InitResult
from ffinit_core.session import InitializerSession

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Request:
    """Run the attempt ending at window ``window_index`` with option overrides ``params``;
    compare=True also runs every method on the same window; explain=True explains the
    window's attempt instead (app/explain_view.py: each ingredient ideal in turn)."""

    request_id: int
    window_index: int
    params: dict[str, Any]
    compare: bool = False
    track: bool = False
    explain: bool = False
    submitted: float = field(default_factory=time.perf_counter)


class LatestWorker:
    """Single thread; ``submit`` replaces any request not yet started (latest wins)."""

    def __init__(
        self,
        handle: Callable[[Request], Any],
        *,
        on_dropped: Callable[[Request], None] | None = None,
        on_error: Callable[[Request, BaseException], None] | None = None,
        idle_step: Callable[[], bool] | None = None,
        on_submit: Callable[[Request], None] | None = None,
    ):
        self._handle = handle
        self._on_dropped = on_dropped
        self._on_error = on_error
        self._on_submit = on_submit  # e.g. interrupt a running background step
        self.idle_step = idle_step  # returns True while it has more background work
        self._pending: Request | None = None
        self._busy = False
        self._background = idle_step is not None
        self._wakes = 0  # wake() calls: background work announced while a step ran
        self._cv = threading.Condition()
        self._stop = False
        self.ran = 0
        self.dropped = 0
        self._thread = threading.Thread(target=self._loop, name="ffinit-worker", daemon=True)
        self._thread.start()

    def submit(self, request: Request) -> None:
        with self._cv:
            stale, self._pending = self._pending, request
            self._cv.notify_all()
        if self._on_submit is not None:
            self._on_submit(request)
        if stale is not None:
            self.dropped += 1
            if self._on_dropped is not None:
                self._on_dropped(stale)

    def drop_pending(self) -> Request | None:
        """Forget the request not yet started (Cancel); returns it."""
        with self._cv:
            stale, self._pending = self._pending, None
            self._cv.notify_all()
        if stale is not None:
            self.dropped += 1
            if self._on_dropped is not None:
                self._on_dropped(stale)
        return stale

    def queued(self) -> int:
        """Requests waiting (0 or 1: the newest replaces any other)."""
        with self._cv:
            return int(self._pending is not None)

    def wake(self) -> None:
        """New background work exists (e.g. the overview was restarted)."""
        with self._cv:
            self._background = True
            self._wakes += 1
            self._cv.notify_all()

    def _loop(self) -> None:
        while True:
            with self._cv:
                while self._pending is None and not self._stop:
                    if self.idle_step is not None and self._background:
                        break
                    self._cv.wait(timeout=0.2)
                if self._stop:
                    return
                request, self._pending = self._pending, None
                self._busy = request is not None  # a request runs (not a background step)
                wakes = self._wakes
            try:
                if request is not None:
                    try:
                        self._handle(request)
                    except BaseException as exc:  # the app keeps running whatever happens
                        if self._on_error is not None:
                            self._on_error(request, exc)
                        else:
                            traceback.print_exc()
                    self.ran += 1
                else:
                    try:
                        more = bool(self.idle_step())
                    except BaseException:
                        traceback.print_exc()
                        more = False
                    with self._cv:
                        # a wake() during the step announced new work (a restarted
                        # overview): the finished step's "no more" must not discard it
                        self._background = more or self._wakes != wakes
            finally:
                with self._cv:
                    self._busy = False
                    self._cv.notify_all()

    def idle(self) -> bool:
        """No request pending or running (a background step may run: a request interrupts it)."""
        with self._cv:
            return self._pending is None and not self._busy

    def wait_idle(self, timeout: float = 30.0) -> bool:
        """Wait until no request is pending or running (background steps may continue)."""
        deadline = time.monotonic() + timeout
        with self._cv:
            while self._pending is not None or self._busy:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cv.wait(timeout=min(left, 0.05))
        return True

    def stop(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        self._thread.join(timeout=10)


@dataclass
class AttemptOutcome:
    """What one request produced: the attempt's result (or the exception's text)."""

    attempt: int
    window_index: int
    t_new_ns: int
    params: dict[str, Any]
    result: InitResult | None
    error: str | None = None
    compare: dict[str, InitResult] | None = None
    elapsed_ms: float = 0.0
    records: dict[str, Any] = field(default_factory=dict)
    #: the VIO tracked from a successful attempt (track.records.TrackOutcome) when asked
    track: Any = None
    track_error: str | None = None
    #: NEES per block of a successful attempt's newest state against the sequence's truth
    #: (ffinit_core.eval.consistency.nees; None without a truth)
    nees: dict[str, float] | None = None


class StageRecorder:
    """Observer keeping the last record of every stage (the panel draws from them)."""

    def __init__(self) -> None:
        self.records: dict[str, Any] = {}

    def on_stage(self, stage: str, record: Any) -> None:
        self.records[stage] = record


def run_request(
    session: InitializerSession,
    window_index: int,
    params: dict[str, Any],
    *,
    compare: bool = False,
    sink: Any = None,
    attempt: int = 0,
    cancel: Any = None,
    track: bool = False,
) -> AttemptOutcome:
    """The attempt at ``window_index`` with option overrides ``params``, reported to the sink
    (and every registered method on the same window when comparing); never raises for a bad
    attempt or a bad parameter (that is the outcome's ``error``). cancel: a CancelToken
    (methods.base) that stops the attempt (and the compare) when set: a ``cancelled``
    result, not an error."""
    start = time.perf_counter()
    try:
        config = session.config(params)
        t_new_ns = session.t_new_at(window_index, config.window.window_s)
    except Exception as exc:  # noqa: BLE001 - a bad parameter is shown, not raised
        return AttemptOutcome(attempt, window_index, 0, dict(params), None, f"{exc}")
    full = {**config.to_dict(), "window_index": int(window_index), "t_new_ns": t_new_ns}
    if sink is not None:
        sink.begin_attempt(attempt, t_new_ns, full)
    recorder = StageRecorder()
    observers = ((sink,) if sink is not None else ()) + (recorder,)
    try:
        result = session.attempt(t_new_ns, config, observers=observers, cancel=cancel)
    except Exception as exc:  # noqa: BLE001 - a bug in an attempt is shown, the app goes on
        log.exception("the attempt at %d raised", t_new_ns)
        if sink is not None:
            sink.log_exception(exc)
            sink.end_attempt()
        text = f"{type(exc).__name__}: {exc}"
        return AttemptOutcome(attempt, window_index, t_new_ns, full, None, text)
    failure = result.failure
    error = failure.message if failure is not None and failure.category == "error" else None
    compared = None
    if compare:
        compared = {config.method: result}
        for method in session.methods():
            if method != config.method:
                _mark(cancel, f"compare {method}")
                compared[method] = session.attempt(t_new_ns, config, method=method, cancel=cancel)
        if sink is not None:
            sink.log_compare(compared)
    tracked, track_error = None, None
    if track and result.success:
        _mark(cancel, "track (VIO)")  # the running line: not the attempt's last stage
        tracked, track_error = track_attempt(session, result, config)
        if sink is not None and tracked is not None:
            sink.log_track(tracked)
    if sink is not None:
        sink.end_attempt()
    return AttemptOutcome(
        attempt,
        window_index,
        t_new_ns,
        full,
        result,
        error,
        compared,
        (time.perf_counter() - start) * 1e3,
        recorder.records,
        tracked,
        track_error,
        attempt_nees(session, result),
    )


def attempt_nees(session: InitializerSession, result: Any) -> dict[str, float] | None:
    """The core's NEES of a successful attempt against the sequence's truth, or None (no
    truth there, or it cannot be computed: never an error for the app)."""
    from ffinit_core.eval.consistency import nees, newest_truth

    if not getattr(result, "success", False):
        return None
    try:
        return nees(result, newest_truth(session.sequence, result.t_new_ns))
    except Exception:  # noqa: BLE001 - a display extra, the attempt stands
        log.exception("NEES of the attempt at %d", result.t_new_ns)
        return None


def _mark(token: Any, stage: str) -> None:
    """Say on the cancel token which step of the request runs (the running indicator)."""
    if token is not None and hasattr(token, "stage"):
        token.stage = stage


def track_attempt(session: InitializerSession, result: Any, config: Any) -> tuple[Any, str | None]:
    """(TrackOutcome, None) of the VIO started from a successful ``result`` over track_window
    (ffinit_core.track.evaluate.track_result), or (None, the error's text): a tracker that
    raises (e.g. a sequence without ground truth) is shown, never kills the app."""
    from ffinit_core.track.evaluate import track_result

    try:
        return track_result(session.sequence, result, config), None
    except Exception as exc:  # noqa: BLE001 - shown in the status, the app goes on
        log.exception("tracking from the attempt at %d raised", result.t_new_ns)
        return None, f"{type(exc).__name__}: {exc}"
