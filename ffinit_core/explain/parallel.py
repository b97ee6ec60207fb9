"""The trials in worker processes: ``PoolRunner`` runs them in a ``session_pool.SessionPool``
(each worker its own session on the same sequence: the frame cache, the emulator and the
window memo are not thread-safe).

Only plain data crosses: the task (``TrialTask``: time, config, substitution names; the
worker prepares the Change itself), the answer (``TrialReply``) and, when the caller has
observers, every stage record, pickled in the worker (``run_recorded``) and replayed to them
afterwards in the order the tasks were given. A worker that crashes or dies makes that
trial an ``error`` (``error.WorkerDied``) and is restarted.
"""

from __future__ import annotations

import io
import logging
import pickle
import types
from typing import Any

from ffinit_core.explain.results import Outcome
from ffinit_core.explain.substitutions import BY_NAME
from ffinit_core.explain.trials import ObserversFor, TrialReply, TrialTask, run_trial
from ffinit_core.methods.base import notify
from ffinit_core.session import InitializerSession
from ffinit_core.session_pool import SessionPool, WorkerFailure

log = logging.getLogger(__name__)

#: The substitutions that make their own prediction, longest first (see PoolRunner).
LONGEST_FIRST = ("keyframes", "window", "model")


class _Recorder:
    """An observer keeping (stage, record) for the caller's observers, in the worker. The
    window's images are loaded (the app's sink shows them, and its loader does not pickle)."""

    def __init__(self):
        self.stages: list[tuple[str, Any]] = []

    def on_stage(self, stage: str, record: Any) -> None:
        if stage == "window" and hasattr(record, "keyframe_images"):
            record.keyframe_images()
        self.stages.append((stage, record))

    def blobs(self) -> list[bytes]:
        out = []
        for item in self.stages:
            try:
                buf = io.BytesIO()
                _PortablePickler(buf, pickle.HIGHEST_PROTOCOL).dump(item)
                out.append(buf.getvalue())
            except Exception:  # noqa: BLE001 - a record holding a live object: not shown
                log.debug("stage %s does not pickle; not recorded", item[0], exc_info=True)
        return out


def _none() -> None:
    return None


class _PortablePickler(pickle.Pickler):
    """Pickles a stage record with what cannot cross, or is not shown, as None: local
    functions (a Window's loader) and the solver's gtsam objects (RefinedSolution's graph,
    values and information: the covariance stage's opaque problem; a graph of custom
    factors does not pickle)."""

    def reducer_override(self, obj: Any) -> Any:
        if isinstance(obj, types.FunctionType) and (
            "<locals>" in obj.__qualname__ or obj.__name__ == "<lambda>"
        ):
            return _none, ()
        if type(obj).__module__.startswith("gtsam"):
            return _none, ()
        return NotImplemented


def run_recorded(session: InitializerSession, task: TrialTask) -> TrialReply:
    """One trial in a worker's own session (session_pool's fn), its stages recorded when
    the task asks for them."""
    rec = _Recorder() if task.record else None
    reply = run_trial(session, task, None if rec is None else (lambda _label: (rec,)))
    if rec is not None:
        reply.stages = rec.blobs()
    return reply


def run_chain(session: InitializerSession, tasks: list[TrialTask]) -> list[TrialReply]:
    """Trials one after another in one worker (they share its session's memo)."""
    return [run_recorded(session, task) for task in tasks]


def _failed(names: tuple[str, ...], got: WorkerFailure) -> TrialReply:
    """A task that raised or whose worker died: that trial's ``error``."""
    label = "original" if not names else " + ".join(BY_NAME[n].title for n in names)
    outcome = Outcome(False, "error", f"error.{got.kind}", got.message)
    return TrialReply(names, label, outcome)


def _replay(replies: list[TrialReply], observers_for: ObserversFor | None) -> None:
    """The recorded stages to the caller's observers, one substituted attempt after another."""
    if observers_for is None:
        return
    for r in replies:
        if r.why is not None or r.outcome is None:
            continue
        observers = tuple(observers_for(r.label))
        for blob in r.stages:
            try:
                stage, record = pickle.loads(blob)
            except Exception:  # noqa: BLE001 - e.g. a partial of a local function
                log.debug("a recorded stage of %s does not unpickle", r.label, exc_info=True)
                continue
            notify(observers, stage, record)


def _longest_first(task: TrialTask) -> int:
    name = task.names[0] if len(task.names) == 1 else ""
    return LONGEST_FIRST.index(name) if name in LONGEST_FIRST else len(LONGEST_FIRST)


class PoolRunner:
    """The trials in the pool's workers, answered in task order (``trials.Runner``).

    The original and the singles its prediction serves (``keeps_prediction``) are one
    chain, run in one worker so that the prediction is made once; the model, the longer
    window, the keyframes (a prediction each) and the pairs are tasks of their own. Longest
    first (what a worker frees up for next): twice the keyframes (a prediction of twice the
    frames), the chain (K = 2000's refinement most of it), the longer window, the perfect
    model. A chain lost to a crash runs again one attempt per task, so that only the attempt
    that crashed is lost. The recorded stages are replayed in task order.
    """

    def __init__(self, pool: SessionPool, observers_for: ObserversFor | None = None):
        self.pool = pool
        self.observers_for = observers_for
        self.record = observers_for is not None

    def run(self, tasks: list[TrialTask]) -> list[TrialReply]:
        shared: list[TrialTask] = []
        own: list[TrialTask] = []
        for t in tasks:
            keeps = not t.names or (len(t.names) == 1 and BY_NAME[t.names[0]].keeps_prediction)
            (shared if keeps else own).append(t)
        own.sort(key=_longest_first)
        chains = [[t] for t in own[:1]] + ([shared] if shared else []) + [[t] for t in own[1:]]
        got = self.pool.run(run_chain, chains)
        out: dict[tuple[str, ...], TrialReply] = {}
        for chain, replies in zip(chains, got, strict=True):
            if isinstance(replies, WorkerFailure) and len(chain) > 1:
                replies = self.pool.run(run_recorded, chain)
            elif isinstance(replies, WorkerFailure):
                replies = [replies]
            for t, r in zip(chain, replies, strict=True):
                out[t.names] = _failed(t.names, r) if isinstance(r, WorkerFailure) else r
        ordered = [out[t.names] for t in tasks]
        _replay(ordered, self.observers_for)
        return ordered
