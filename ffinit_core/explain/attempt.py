"""``explain_attempt``: the explanation of one attempt (see the package doc)."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from typing import Any

from ffinit_core.explain.parallel import PoolRunner
from ffinit_core.explain.results import Explanation
from ffinit_core.explain.trials import LocalRunner, run_trials
from ffinit_core.explain.verdict import decide
from ffinit_core.options import InitConfig
from ffinit_core.session import InitializerSession
from ffinit_core.session_pool import SessionPool, SessionSpec, resolve_jobs, shared_pool
from ffinit_core.types import NS_PER_S

log = logging.getLogger(__name__)


def explain_attempt(
    session: InitializerSession,
    t_new_ns: int,
    config: InitConfig | None = None,
    *,
    original: Any = None,
    pairs: bool = True,
    observers_for: Callable[[str], Sequence[Any]] | None = None,
    jobs: int | None = 1,
    pool: SessionPool | None = None,
) -> Explanation:
    """Explain the attempt at t_new_ns (see the package doc); never raises for a bad attempt.

    original: its InitResult when the caller has it (else it is run first). observers_for
    (label -> observers): e.g. the app's Rerun sink, to record every substituted attempt as
    its own entity. jobs: worker processes for the substitutions (1, the default: one after
    another in this session; None: the cores); pool: a SessionPool to use instead of the shared one.
    The parallel path gives the same explanation as the serial one (times aside); a session
    whose attempts cannot run in another process (see SessionSpec.of) runs serially.
    """
    t_all = time.perf_counter()
    config = config or session.config()
    if pool is None and resolve_jobs(jobs) > 1:
        spec = SessionSpec.of(session)
        if isinstance(spec, str):
            log.info("the explanation runs in this process: %s", spec)
        else:
            pool = shared_pool(spec, resolve_jobs(jobs))
    runner = (LocalRunner(session, observers_for) if pool is None
              else PoolRunner(pool, observers_for))  # fmt: skip
    original, base, trials, not_possible = run_trials(runner, t_new_ns, config, original, pairs)
    t_window = int(original.t_new_ns)
    cause, names, verdict = decide(base, trials)
    seq = session.sequence
    t_frames = getattr(getattr(seq, "frames", None), "t_ns", None)
    t0 = int(t_frames[0]) if t_frames is not None and len(t_frames) else t_window
    return Explanation(
        seq=str(getattr(seq, "name", "")),
        t_new_ns=t_window,
        t_new_s=(t_window - t0) / NS_PER_S,
        method=config.method,
        model=str(getattr(original, "model", config.model)),
        original=base,
        trials=trials,
        not_possible=not_possible,
        verdict=verdict,
        cause=cause,
        explained_by=names,
        time_ms=1e3 * (time.perf_counter() - t_all),
    )
