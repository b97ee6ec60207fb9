"""The trials of one explanation, on one path whoever runs them.

``run_trials`` asks a runner for the original (unless given) and every single substitution,
then, when no single one answers, for the pairs (they depend on the singles' outcomes). A
runner runs ``TrialTask`` s (plain data) and answers ``TrialReply`` s in task order:
``LocalRunner`` is the pool of one (this process's session, one trial after another; the
caller's observers see every stage as it happens), ``parallel.PoolRunner`` the worker
processes of a ``session_pool.SessionPool``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from ffinit_core.explain.results import Outcome, SubstitutionNotPossible, Trial
from ffinit_core.explain.substitutions import (
    BY_NAME,
    SUBSTITUTIONS,
    Case,
    Change,
    choose_pairs,
    prepare_change,
)
from ffinit_core.explain.verdict import delta, settled
from ffinit_core.options import InitConfig
from ffinit_core.session import InitializerSession

#: label -> the observers of that attempt's stages (e.g. the app's Rerun sink)
ObserversFor = Callable[[str], Sequence[Any]]


@dataclass
class TrialTask:
    """One attempt of an explanation (plain data): names () is the original; t_case_ns the
    window time the substitutions are prepared at; record: keep its stages for the caller's
    observers (in a worker process)."""

    t_new_ns: int
    t_case_ns: int
    config: InitConfig
    names: tuple[str, ...]
    record: bool = False


@dataclass
class TrialReply:
    """A trial's answer: the outcome, or why the substitution is not possible; ``shape``
    (label, overrides, whether it replaces the model / the sequence) is what ``combine``
    needs of its Change; ``stages``: the attempt's (stage, record) pairs, pickled one by one,
    when recorded for the caller's observers."""

    names: tuple[str, ...]
    label: str
    outcome: Outcome | None = None
    why: str | None = None
    shape: Change | None = None
    t_window: int | None = None
    model: str | None = None
    stages: list[bytes] = field(default_factory=list)


@dataclass
class Original:
    """What the explanation needs of the original attempt (as of an InitResult)."""

    t_new_ns: int
    model: str


class Runner(Protocol):
    record: bool

    def run(self, tasks: list[TrialTask]) -> list[TrialReply]: ...


def run_change(
    session: InitializerSession,
    t_new_ns: int,
    config: InitConfig,
    change: Change,
    observers: Sequence[Any] = (),
) -> Outcome:
    """One substituted attempt, flattened; an exception (e.g. an option the table refuses)
    is its ``error`` outcome."""
    try:
        result = session.attempt(
            t_new_ns, config.replace(**change.overrides), observers=tuple(observers),
            model=change.model, sequence=change.sequence,
        )  # fmt: skip
        return Outcome.from_result(result)
    except Exception as exc:  # noqa: BLE001
        return Outcome(False, "error", f"error.{type(exc).__name__}", str(exc))


def run_trial(
    session: InitializerSession, task: TrialTask, observers_for: ObserversFor | None = None
) -> TrialReply:
    """One attempt of an explanation in this session: the original, or the substitutions
    prepared here (their observers asked for by the change's label)."""

    def observers(label: str) -> tuple:
        return tuple(observers_for(label)) if observers_for is not None else ()

    if not task.names:
        result = session.attempt(task.t_new_ns, task.config, observers=observers("original"))
        return TrialReply((), "original", Outcome.from_result(result),
                          t_window=int(result.t_new_ns), model=str(result.model))  # fmt: skip
    change = prepare_change(Case(session, task.t_case_ns, task.config), task.names)
    if isinstance(change, str):
        return TrialReply(task.names, BY_NAME[task.names[0]].title, why=change)
    outcome = run_change(session, task.t_new_ns, task.config, change, observers(change.label))
    shape = Change(change.label, dict(change.overrides),
                   True if change.model is not None else None,
                   True if change.sequence is not None else None)  # fmt: skip
    return TrialReply(task.names, change.label, outcome, shape=shape)


class LocalRunner:
    """The pool of one: every trial in this process's session, one after another (they
    share its memo: the original prediction serves four of them); the caller's observers
    see every stage as it happens."""

    record = False

    def __init__(self, session: InitializerSession, observers_for: ObserversFor | None = None):
        self.session = session
        self.observers_for = observers_for

    def run(self, tasks: list[TrialTask]) -> list[TrialReply]:
        return [run_trial(self.session, task, self.observers_for) for task in tasks]


def not_possible_why(outcome: Outcome) -> str | None:
    """Why a substituted attempt that ran turns out not to be possible, or None."""
    if outcome.reason == f"error.{SubstitutionNotPossible.__name__}":
        return outcome.message
    if outcome.reason == "error.DataError" and "no such entry" in outcome.message:
        # a replay-only prediction cache (a real model): other keyframes are not in it
        return "the prediction cache has no prediction of its keyframes (ffinit-predict)"
    return None


class _Trials:
    """The trials of one explanation, in the order they were asked for; a trial whose
    attempt shows it was not possible goes to ``late`` (listed after the prepared ones)."""

    def __init__(self, base: Outcome):
        self.base = base
        self.trials: list[Trial] = []
        self.late: list[dict] = []

    def add(self, reply: TrialReply) -> None:
        names, label, outcome = reply.names, reply.label, reply.outcome
        why = reply.why if reply.why is not None else not_possible_why(outcome)
        if why is not None:
            self.late.append({"name": "+".join(names), "label": label, "why": why})
            return
        causes = tuple(dict.fromkeys(BY_NAME[n].cause for n in names))
        trial = Trial(names, label, "+".join(causes), outcome, delta(self.base, outcome))
        self.trials.append(trial)


def run_trials(
    runner: Runner, t_new_ns: int, config: InitConfig, original: Any, pairs: bool
) -> tuple[Any, Outcome, list[Trial], list[dict]]:
    """(original, its Outcome, trials, not possible): the original (unless given: its
    InitResult) and the singles, then the pairs when no single answers. The substitutions
    are prepared at the nearest frame's time (``Case.t_new_ns`` only picks that frame:
    ``frames.nearest`` of t_new_ns and of the original's window end agree)."""
    t_case = int(original.t_new_ns) if original is not None else int(t_new_ns)

    def task(names: tuple[str, ...]) -> TrialTask:
        return TrialTask(int(t_new_ns), t_case, config, names, runner.record)

    first: list[tuple[str, ...]] = [()] if original is None else []
    replies = runner.run([task(n) for n in first + [(s.name,) for s in SUBSTITUTIONS]])
    if original is None:
        got = replies.pop(0)
        original = Original(got.t_window if got.t_window is not None else int(t_new_ns),
                            got.model or config.model)  # fmt: skip
        base = got.outcome
    else:
        base = Outcome.from_result(original)
    not_possible = [{"name": r.names[0], "label": r.label, "why": r.why}
                    for r in replies if r.why is not None]  # fmt: skip
    out = _Trials(base)
    shapes: dict[str, Change] = {}
    for r in replies:
        if r.why is None:
            out.add(r)
            if r.shape is not None:
                shapes[r.names[0]] = r.shape
    if pairs and not settled(base, out.trials):
        chosen = [names for names, _ in choose_pairs(shapes)]
        for r in runner.run([task(n) for n in chosen]):
            out.add(r)  # a pair refused where it runs (``why``) is listed late
    return original, base, out.trials, not_possible + out.late
