"""Why did an attempt fail? Counterfactual attribution by substituting one ingredient.

An attempt is re-run on the same window (``InitializerSession.attempt``: the same option
table, the same method registry, the same prediction memo) with one ingredient replaced by
its ideal, and with a few pairs of them when no single one is enough:

==========  ===========  =====================================================================
name        cause        the substitution
==========  ===========  =====================================================================
model       model        simulated data: the ``perfect`` emulator on the same keyframes; real
                         data with ground truth: the model's depths with the true relative poses
biases      biases       the preintegration linearized at the true biases (``bias = truth``)
noise       noise        the spec's IMU regenerated without white noise (same motion, biases)
samples     samples      the most samples the option table allows (``K = 2000``)
ransac      ransac       RANSAC switched on (off) where it was off (on)
ransac_it   ransac       5x the RANSAC iterations
window      motion       a longer window, same newest frame (2 L, else 1.5 L)
keyframes   motion       twice the keyframes
==========  ===========  =====================================================================

The verdict names the smallest set of substitutions that turns the failure into a success:
singles first, then pairs. When several singles succeed, the one that leaves the smallest
gravity error explains the most (a success far from the truth is a lucky one); without truth,
the one a user can act on (an option: samples, RANSAC, the window) comes before an ideal no
real run has (a perfect model, true biases, a noise-free IMU). The others are listed. On a
success the verdict names the single (else pair) that removes most (>= half) of the gravity
error. Pairs run only when no single answers. A substitution the data do not allow (no
ground truth, no spec, a method that samples no point maps) is listed with the reason and
the others still run.

The attempts are independent but for the pairs, which depend on the singles' outcomes: with
``jobs`` > 1 (None: the cores; the default is 1, as starting the pool costs more than it
saves for a one-off explanation, measured in docs/explain.md) the original and the singles
run at once in the worker processes of a ``session_pool.SessionPool`` (each its own session
on the same sequence: the frame cache, the emulator and the window memo are not
thread-safe), then the pairs.
Only plain data crosses: the task (``TrialTask``: time, config, substitution names; the
worker prepares the Change itself), the answer (``TrialReply``: the Outcome, or why not
possible, and the Change's shape for ``combine``), and, when the caller has observers,
every stage record, replayed to them afterwards in the serial order. The explanation is
the serial one (``jobs=1``), times aside. A worker that crashes or dies makes that trial an
``error`` (``error.WorkerDied``) and is restarted.

Nothing here imports a UI; the result (``Explanation``) is plain data (``to_dict``). The
failing check is read from ``InitResult.failure`` (category, reason, measured, threshold);
every check of the attempt (``InitResult.checks``, ``Check.to_dict``) goes to
``Outcome.checks``.
"""

from __future__ import annotations

import dataclasses
import io
import logging
import math
import pickle
import time
import types
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ffinit_core.errors import FFInitError
from ffinit_core.init.metrics import ERROR_KEYS
from ffinit_core.methods import get_method
from ffinit_core.methods.base import notify
from ffinit_core.models.base import Prediction, camera_poses, depth_maps
from ffinit_core.options import OPTIONS, InitConfig
from ffinit_core.session import InitializerSession, PredictionMemo
from ffinit_core.session_pool import (
    SessionPool,
    SessionSpec,
    WorkerFailure,
    resolve_jobs,
    shared_pool,
)
from ffinit_core.types import NS_PER_S, ImuData

log = logging.getLogger(__name__)

#: Methods whose attempt samples the point maps and runs RANSAC (methods/stages.py
#: feature_free_linear): the samples and RANSAC substitutions apply to them only.
SAMPLING_METHODS = ("ff", "sc")
#: Causes in the order of the verdict's tie-break without truth: what a user can change first.
CAUSE_TIER = {"samples": 0, "ransac": 0, "motion": 0, "biases": 1, "noise": 1, "model": 1}
CAUSE_TEXT = {
    "model": "the model",
    "biases": "the IMU biases",
    "noise": "the IMU noise",
    "samples": "the samples",
    "ransac": "RANSAC",
    "motion": "the motion",
}
#: Pairs tried (the first MAX_PAIRS the data allow) when no single substitution is enough.
PAIRS = (
    ("biases", "noise"),
    ("model", "biases"),
    ("model", "window"),
    ("model", "noise"),
    ("window", "keyframes"),
    ("samples", "ransac"),
)
MAX_PAIRS = 3
#: A substitution "removes most of the error" of a success when it removes this share.
MOST = 0.5
#: Failure categories in pipeline order (a later one is progress).
STAGE_ORDER = {"obs": 0, "lin": 1, "nl": 2, "cov": 3, "error": -1}


class SubstitutionNotPossible(FFInitError):
    """Raised inside a substituted attempt when the data turn out not to allow it."""


# ---------------------------------------------------------------------- plain results
@dataclass
class Outcome:
    """One attempt, flattened: success or the failing check (measured vs threshold), the
    errors against the truth (ERROR_KEYS, None without truth), its time."""

    success: bool
    category: str = ""
    reason: str = ""
    message: str = ""
    measured: float | None = None
    threshold: float | None = None
    errors: dict = field(default_factory=dict)
    time_ms: float | None = None
    checks: list = field(default_factory=list)  # InitResult.checks, as Check.to_dict()

    @property
    def gravity_deg(self) -> float | None:
        """The headline error: the refined gravity error, else the linear one."""
        g = self.errors.get("gravity_deg_refined")
        return self.errors.get("gravity_deg_linear") if g is None else g

    @classmethod
    def from_result(cls, result: Any) -> Outcome:
        f = getattr(result, "failure", None)
        checks = [c.to_dict() if hasattr(c, "to_dict") else dict(c)
                  for c in (getattr(result, "checks", None) or [])]  # fmt: skip
        return cls(
            success=bool(result.success) and f is None,
            category="" if f is None else f.category,
            reason="" if f is None else f.reason,
            message="" if f is None else f.message,
            measured=None if f is None else _num(f.measured),
            threshold=None if f is None else _num(f.threshold),
            errors={k: _num((result.errors or {}).get(k)) for k in ERROR_KEYS},
            time_ms=_num((result.timing_ms or {}).get("total")),
            checks=checks,
        )

    def check_text(self) -> str:
        """``success`` or ``nl.residual 0.71 > 0.55``."""
        if self.success:
            return "success"
        if self.measured is not None and self.threshold is not None:
            return f"{self.reason} {self.measured:.3g} vs {self.threshold:.3g}"
        return self.reason


@dataclass
class Trial:
    """One substituted attempt: which substitutions (names), what they changed, the outcome
    and its change from the original (``delta``: error differences, trial - original)."""

    names: tuple[str, ...]
    label: str
    cause: str
    outcome: Outcome
    delta: dict = field(default_factory=dict)

    @property
    def gravity_deg(self) -> float | None:
        return self.outcome.gravity_deg


@dataclass
class Explanation:
    """The explanation of one attempt (see the module doc)."""

    seq: str
    t_new_ns: int
    t_new_s: float
    method: str
    model: str
    original: Outcome
    trials: list[Trial]
    not_possible: list[dict]  # {name, label, why}
    verdict: str
    cause: str  # "biases", "model", "biases+noise", ... or "unexplained" / "unattributed"
    explained_by: tuple[str, ...]
    time_ms: float

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def trial(self, *names: str) -> Trial | None:
        """The trial of exactly these substitutions, or None."""
        want = tuple(names)
        return next((t for t in self.trials if t.names == want), None)

    def table(self) -> str:
        """The human table: one row per attempt, original first, then the not-possible."""
        rows = [("original", self.original)] + [(t.label, t.outcome) for t in self.trials]
        w = max(len(r[0]) for r in rows) + 2
        lines = [f"{'attempt':{w}s}{'outcome':44s}{'gravity (deg)':>14s}{'change':>9s}"]
        g0 = self.original.gravity_deg
        for label, o in rows:
            g = o.gravity_deg
            d = "" if g is None or g0 is None or o is self.original else f"{g - g0:+.2f}"
            lines.append(f"{label:{w}s}{o.check_text():44s}{_fmt(g):>14s}{d:>9s}")
        for n in self.not_possible:
            lines.append(f"{n['label']:{w}s}not possible: {n['why']}")
        lines.append(f"verdict: {self.verdict}")
        return "\n".join(lines)


def explanation_from_dict(d: dict) -> Explanation:
    """An Explanation back from its ``to_dict`` (JSON lines, ``--json``)."""
    d = dict(d)
    d["original"] = Outcome(**d["original"])
    d["trials"] = [
        Trial(tuple(t["names"]), t["label"], t["cause"], Outcome(**t["outcome"]), t["delta"])
        for t in d["trials"]
    ]
    d["explained_by"] = tuple(d["explained_by"])
    return Explanation(**d)


def _num(v: Any) -> float | None:
    if v is None:
        return None
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _fmt(x: float | None, fmt: str = ".2f") -> str:
    return "–" if x is None else format(x, fmt)


# ---------------------------------------------------------------------- substitutions
@dataclass
class Change:
    """What one substitution does to the attempt: option overrides, a model used instead of
    the config's, a variant of the sequence. ``label`` says it in words."""

    label: str
    overrides: dict = field(default_factory=dict)
    model: Any = None
    sequence: Any = None


@dataclass
class Case:
    """The attempt being explained."""

    session: InitializerSession
    t_new_ns: int  # of the original window (its newest frame)
    config: InitConfig


def _sub_model(case: Case) -> Change | str:
    cfg, seq = case.config, case.session.sequence
    if not get_method(cfg.method).uses_prediction:
        return f"{cfg.method} uses no point maps"
    if getattr(seq, "gt", None) is None:
        return "no ground truth: neither a perfect model nor true poses"
    frames = seq.frames
    if getattr(seq, "synthetic", False) and getattr(frames, "depth_paths", None) is not None:
        if cfg.model.removeprefix("emulator:") == "perfect":
            return "the model is already the perfect one"
        # emulator: spelled out, so that with a prediction cache it computes (and stores)
        return Change("the perfect model", {"model": "emulator:perfect"})
    inner = case.session.model(cfg)
    return Change("the true relative poses", model=PredictionMemo(TruePosesModel(inner, seq)))


def _sub_biases(case: Case) -> Change | str:
    seq = case.session.sequence
    if case.config.bias == "truth":
        return "the biases are already the true ones"
    gt = getattr(seq, "gt", None)
    if gt is None:
        return "no ground truth"
    if gt.biases(case.t_new_ns) is None:
        return "the ground truth has no IMU biases"
    return Change("the true biases", {"bias": "truth"})


def _sub_noise(case: Case) -> Change | str:
    got = noise_free_sequence(case.session.sequence)
    return got if isinstance(got, str) else Change("a noise-free IMU", sequence=got)


def _sub_samples(case: Case) -> Change | str:
    if case.config.method not in SAMPLING_METHODS:
        return f"{case.config.method} samples no point maps"
    k_max = int(OPTIONS["K"].hi)
    if case.config.sampling.K >= k_max:
        return f"K is already the option's maximum ({k_max})"
    return Change(f"K = {k_max} samples", {"K": k_max})


def _sub_ransac(case: Case) -> Change | str:
    if case.config.method not in SAMPLING_METHODS:
        return f"{case.config.method} runs no RANSAC"
    on = case.config.ransac.enabled
    return Change("RANSAC off" if on else "RANSAC on", {"ransac": not on})


def _sub_ransac_iterations(case: Case) -> Change | str:
    if case.config.method not in SAMPLING_METHODS:
        return f"{case.config.method} runs no RANSAC"
    if not case.config.ransac.enabled:
        return "RANSAC is off (see RANSAC on)"
    hi = int(OPTIONS["ransac_iterations"].hi)
    n = min(5 * case.config.ransac.iterations, hi)
    if n <= case.config.ransac.iterations:
        return f"the iterations are already the option's maximum ({hi})"
    return Change(f"{n} RANSAC iterations", {"ransac_iterations": n})


def _sub_window(case: Case) -> Change | str:
    spec = OPTIONS["window"]
    L = case.config.window.window_s
    frames = case.session.sequence.frames
    t_new = int(frames.t_ns[frames.nearest(case.t_new_ns)])
    room = (t_new - int(frames.t_ns[0])) / NS_PER_S
    for factor in (2.0, 1.5):
        L2 = min(round(L * factor / spec.step) * spec.step, spec.hi)
        if L2 > L and L2 <= room + 1e-6:
            return Change(f"a {L2:g} s window", {"window": float(f"{L2:.6g}")})
    return f"no longer window fits: the sequence starts {room:.2f} s before this frame"


def _sub_keyframes(case: Case) -> Change | str:
    n = case.config.window.keyframes
    n2 = min(2 * n, int(OPTIONS["keyframes"].hi))
    if n2 <= n:
        return f"the keyframes are already the option's maximum ({n})"
    return Change(f"{n2} keyframes", {"keyframes": n2})


@dataclass(frozen=True)
class Substitution:
    name: str
    cause: str
    title: str  # what it is, for the not-possible list
    prepare: Callable[[Case], Change | str]
    #: the original's prediction serves it (the same model and keyframes): in parallel it
    #: runs in the original's worker, after it, so the prediction is made once
    keeps_prediction: bool = True


SUBSTITUTIONS: tuple[Substitution, ...] = (
    Substitution("model", "model", "the ideal model", _sub_model, False),
    Substitution("biases", "biases", "the true biases", _sub_biases),
    Substitution("noise", "noise", "a noise-free IMU", _sub_noise),
    Substitution("samples", "samples", "more samples", _sub_samples),
    Substitution("ransac", "ransac", "RANSAC toggled", _sub_ransac),
    Substitution("ransac_it", "ransac", "more RANSAC iterations", _sub_ransac_iterations),
    Substitution("window", "motion", "a longer window", _sub_window, False),
    Substitution("keyframes", "motion", "more keyframes", _sub_keyframes, False),
)
BY_NAME = {s.name: s for s in SUBSTITUTIONS}


def combine(a: Change, b: Change) -> Change | None:
    """Both changes at once, or None when they touch the same ingredient differently."""
    if (a.model is not None and b.model is not None) or (
        a.sequence is not None and b.sequence is not None
    ):
        return None
    for k in set(a.overrides) & set(b.overrides):
        if a.overrides[k] != b.overrides[k]:
            return None
    return Change(
        f"{a.label} + {b.label}",
        {**a.overrides, **b.overrides},
        a.model if a.model is not None else b.model,
        a.sequence if a.sequence is not None else b.sequence,
    )


# ---------------------------------------------------------------------- ideal ingredients
class TruePosesModel:
    """A point-map model's depths with the true relative poses (real data with truth).

    Each cell keeps the depth z it has in its own predicted camera (models.base.depth_maps)
    and is placed on its pixel ray in the true pose: P_C0 = R_C0_Ci (z ray) + p_C0_Ci / s,
    where s (metres per predicted unit) fits the true keyframe positions to the predicted
    ones, sum(p_true . p_pred) / sum |p_pred|^2. A model without camera poses cannot be
    separated into depths and poses: the attempt reports SubstitutionNotPossible.
    """

    def __init__(self, inner: Any, sequence: Any):
        self.inner = inner
        self.sequence = sequence
        self.name = f"{getattr(inner, 'name', 'model')}+true_poses"

    def key(self) -> str:
        return f"{self.inner.key()}:true_poses"

    def predict(self, images: np.ndarray, camera: Any, t_ns: np.ndarray) -> Prediction:
        pred = self.inner.predict(images, camera, t_ns)
        z = depth_maps(pred)
        if z is None:
            raise SubstitutionNotPossible(
                f"model {pred.model} gives no camera poses: its depths cannot be kept apart"
            )
        R_true, p_true = true_relative_poses(self.sequence, np.asarray(t_ns, np.int64))
        _, p_pred = camera_poses(pred)
        denom = float(np.sum(p_pred * p_pred))
        s = float(np.sum(p_true * p_pred)) / denom if denom > 1e-12 else 0.0
        if not s > 0:
            s = float(pred.meta.get("true_scale") or 1.0)
        p_units = p_true / s
        H, W = z.shape[1:]
        u = (np.arange(W) - camera.cx) / camera.fx
        v = (np.arange(H) - camera.cy) / camera.fy
        rays = np.stack(np.broadcast_arrays(u[None, :], v[:, None], np.ones((1, 1))), -1)
        pts = np.einsum("nkl,hwl->nhwk", R_true, rays) * z[..., None] + p_units[:, None, None]
        valid = np.isfinite(z)
        pts[~valid] = 0.0
        conf = np.where(valid, np.asarray(pred.conf), 0.0).astype(np.float32)
        meta = {**pred.meta, "R_C0_Ci": R_true.tolist(), "p_C0_Ci": p_units.tolist()}
        return Prediction(pts.astype(np.float32), conf, self.name, meta)


def true_relative_poses(sequence: Any, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R_C0_Ci [N,3,3], p_C0_Ci [N,3] (m) of the keyframes from the ground truth and T_I_C."""
    gt, calib = sequence.gt, sequence.calib
    R_G_I = gt.rotation(t_ns).as_matrix()
    p_G_I = gt.position(t_ns)
    R_G_C = R_G_I @ calib.R_I_C
    p_G_C = p_G_I + R_G_I @ calib.p_I_C
    R_C0_G = R_G_C[0].T
    return R_C0_G[None] @ R_G_C, (p_G_C - p_G_C[0]) @ R_C0_G.T


#: noise-free variants of the last few sequences: id -> (the sequence, its variant or why not)
_NOISE_FREE: dict[int, tuple[Any, Any]] = {}
_NOISE_FREE_KEEP = 4


def noise_free_sequence(sequence: Any) -> Any | str:
    """The sequence with its IMU regenerated from its spec without white noise (same motion,
    same biases and bias walk: the simulator draws them from streams of their own), or the
    reason it cannot be: no spec, a spec without noise, an IMU that is not the spec's.
    Kept for the last few sequences (a replayed trajectory's spline fit takes a second)."""
    hit = _NOISE_FREE.get(id(sequence))
    if hit is not None and hit[0] is sequence:
        return hit[1]
    got = _noise_free(sequence)
    _NOISE_FREE[id(sequence)] = (sequence, got)
    while len(_NOISE_FREE) > _NOISE_FREE_KEEP:
        _NOISE_FREE.pop(next(iter(_NOISE_FREE)))
    return got


def _noise_free(sequence: Any) -> Any | str:
    spec = getattr(sequence, "spec", None)
    if not spec:
        return "not a simulated sequence (no spec to regenerate its IMU from)"
    flags = dict(spec.get("imu") or {})
    if flags.get("noise") is False:
        return "the spec's IMU has no noise"
    from ffinit_core.sim.generate import spec_imu_variants

    root = Path(getattr(sequence, "root", "."))
    gt_file = (spec.get("trajectory") or {}).get("gt_file")
    base = root.parent if gt_file and (root.parent / gt_file).exists() else root
    try:
        same, clean = (v.imu for v in spec_imu_variants(spec, [{}, {"noise": False}], base))
    except (FFInitError, OSError, KeyError, ValueError) as exc:
        return f"its spec cannot be replayed ({exc})"
    imu = sequence.imu
    if not (
        np.array_equal(same.t_ns, imu.t_ns)
        and np.allclose(same.gyro, imu.gyro, atol=1e-6)
        and np.allclose(same.accel, imu.accel, atol=1e-5)
    ):
        return "its IMU is not the one its spec gives (changed after simulation)"
    return dataclasses.replace(sequence, imu=ImuData(clean.t_ns, clean.gyro, clean.accel))


# ---------------------------------------------------------------------- the explanation
def prepare_change(case: Case, names: tuple[str, ...]) -> Change | str:
    """The change of these substitutions (one, or two combined), or why it is not possible."""
    changes = []
    for name in names:
        try:
            got = BY_NAME[name].prepare(case)
        except Exception as exc:  # noqa: BLE001 - e.g. a model that cannot be built
            got = f"{type(exc).__name__}: {exc}"
        if isinstance(got, str):
            return got
        changes.append(got)
    if len(changes) == 1:
        return changes[0]
    both = combine(*changes)
    return "the two change the same ingredient differently" if both is None else both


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


def not_possible_why(outcome: Outcome) -> str | None:
    """Why a substituted attempt that ran turns out not to be possible, or None."""
    if outcome.reason == f"error.{SubstitutionNotPossible.__name__}":
        return outcome.message
    if outcome.reason == "error.DataError" and "no such entry" in outcome.message:
        # a replay-only prediction cache (a real model): other keyframes are not in it
        return "the prediction cache has no prediction of its keyframes (ffinit-predict)"
    return None


def choose_pairs(changes: dict[str, Change]) -> list[tuple[tuple[str, str], Change]]:
    """The pairs to try (PAIRS order, at most MAX_PAIRS, both possible and compatible)."""
    out: list[tuple[tuple[str, str], Change]] = []
    for a, b in PAIRS:
        if len(out) >= MAX_PAIRS:
            break
        if a in changes and b in changes:
            both = combine(changes[a], changes[b])
            if both is not None:
                out.append(((a, b), both))
    return out


class _Trials:
    """The trials of one explanation, in the order they were asked for; a trial whose
    attempt shows it was not possible goes to ``late`` (listed after the prepared ones)."""

    def __init__(self, base: Outcome):
        self.base = base
        self.trials: list[Trial] = []
        self.late: list[dict] = []

    def add(self, names: tuple[str, ...], label: str, outcome: Outcome) -> None:
        why = not_possible_why(outcome)
        if why is not None:
            self.late.append({"name": "+".join(names), "label": label, "why": why})
            return
        causes = tuple(dict.fromkeys(BY_NAME[n].cause for n in names))
        self.trials.append(
            Trial(names, label, "+".join(causes), outcome, _delta(self.base, outcome))
        )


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
    """Explain the attempt at t_new_ns (see the module doc); never raises for a bad attempt.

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
    if pool is None:
        original, base, trials, not_possible = _serial(
            session, t_new_ns, config, original, pairs, observers_for
        )
    else:
        original, base, trials, not_possible = _parallel(
            pool, t_new_ns, config, original, pairs, observers_for
        )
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


def _serial(session, t_new_ns, config, original, pairs, observers_for) -> tuple:
    """(original, its Outcome, trials, not possible): every attempt in this session, one
    after another (they share its memo: the original prediction serves four of them)."""

    def observers(label: str) -> tuple:
        return tuple(observers_for(label)) if observers_for is not None else ()

    if original is None:
        original = session.attempt(t_new_ns, config, observers=observers("original"))
    base = Outcome.from_result(original)
    case = Case(session, int(original.t_new_ns), config)
    changes: dict[str, Change] = {}
    not_possible: list[dict] = []
    for sub in SUBSTITUTIONS:
        got = prepare_change(case, (sub.name,))
        if isinstance(got, str):
            not_possible.append({"name": sub.name, "label": sub.title, "why": got})
        else:
            changes[sub.name] = got
    out = _Trials(base)
    for name, change in changes.items():
        out.add((name,), change.label,
                run_change(session, t_new_ns, config, change, observers(change.label)))  # fmt: skip
    if pairs and not _settled(base, out.trials):
        for names, both in choose_pairs(changes):
            out.add(names, both.label,
                    run_change(session, t_new_ns, config, both, observers(both.label)))  # fmt: skip
    return original, base, out.trials, not_possible + out.late


# ---------------------------------------------------------------------- in worker processes
@dataclass
class TrialTask:
    """One attempt of an explanation for a worker (plain data): names () is the original;
    t_case_ns the window time the substitutions are prepared at."""

    t_new_ns: int
    t_case_ns: int
    config: InitConfig
    names: tuple[str, ...]
    record: bool = False


@dataclass
class TrialReply:
    """A worker's answer: the outcome, or why the substitution is not possible; ``shape``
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


def run_trial(session: InitializerSession, task: TrialTask) -> TrialReply:
    """One attempt of an explanation in a worker's own session (session_pool's fn)."""
    rec = _Recorder() if task.record else None
    obs = (rec,) if rec is not None else ()
    if not task.names:
        result = session.attempt(task.t_new_ns, task.config, observers=obs)
        return TrialReply((), "original", Outcome.from_result(result),
                          t_window=int(result.t_new_ns), model=str(result.model),
                          stages=rec.blobs() if rec else [])  # fmt: skip
    change = prepare_change(Case(session, task.t_case_ns, task.config), task.names)
    if isinstance(change, str):
        return TrialReply(task.names, BY_NAME[task.names[0]].title, why=change)
    outcome = run_change(session, task.t_new_ns, task.config, change, obs)
    shape = Change(change.label, dict(change.overrides),
                   True if change.model is not None else None,
                   True if change.sequence is not None else None)  # fmt: skip
    return TrialReply(task.names, change.label, outcome, shape=shape,
                      stages=rec.blobs() if rec else [])  # fmt: skip


@dataclass
class _Original:
    """What the explanation needs of an original run in a worker (as of an InitResult)."""

    t_new_ns: int
    model: str


def _failed(names: tuple[str, ...], got: WorkerFailure) -> TrialReply:
    """A task that raised or whose worker died: that trial's ``error``."""
    label = "original" if not names else " + ".join(BY_NAME[n].title for n in names)
    outcome = Outcome(False, "error", f"error.{got.kind}", got.message)
    return TrialReply(names, label, outcome)


def _replay(replies: list[TrialReply], observers_for: Callable | None) -> None:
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


#: The substitutions that make their own prediction, longest first (see _parallel).
LONGEST_FIRST = ("keyframes", "window", "model")


def _longest_first(name: str) -> int:
    return LONGEST_FIRST.index(name) if name in LONGEST_FIRST else len(LONGEST_FIRST)


def run_chain(session: InitializerSession, tasks: list[TrialTask]) -> list[TrialReply]:
    """Attempts one after another in one worker (they share its session's memo)."""
    return [run_trial(session, task) for task in tasks]


def _parallel(pool, t_new_ns, config, original, pairs, observers_for) -> tuple:
    """As ``_serial``, the attempts run by the pool: the original and the singles at once,
    then the pairs (they depend on the singles). The original and the singles its
    prediction serves (``keeps_prediction``) are one chain, run in one worker so that the
    prediction is made once; the model, the longer window and the keyframes (a prediction
    each) are tasks of their own. Longest first (what a worker frees up for next): twice the
    keyframes (a prediction of twice the frames: 0.8-2.8 s on room1 where the whole serial
    explanation takes 4-5 s), the chain (1.5-2 s, K = 2000's refinement most of it), the
    longer window, the perfect model (0.2 s). The substitutions are prepared in the worker at the
    nearest frame's time, as the serial path does (``Case.t_new_ns`` only picks that frame:
    ``frames.nearest`` of t_new_ns and of the original's window end agree).
    """
    record = observers_for is not None
    t_case = int(original.t_new_ns) if original is not None else int(t_new_ns)

    def task(names: tuple[str, ...]) -> TrialTask:
        return TrialTask(int(t_new_ns), t_case, config, names, record)

    def run(chains: list[list[tuple[str, ...]]]) -> dict[tuple[str, ...], TrialReply]:
        """Each chain in one worker; a chain lost to a crash runs again one attempt per
        task, so that only the attempt that crashed is lost."""
        got = pool.run(run_chain, [[task(n) for n in chain] for chain in chains])
        out: dict[tuple[str, ...], TrialReply] = {}
        for chain, replies in zip(chains, got, strict=True):
            if isinstance(replies, WorkerFailure) and len(chain) > 1:
                replies = pool.run(run_trial, [task(n) for n in chain])
            elif isinstance(replies, WorkerFailure):
                replies = [replies]
            for n, r in zip(chain, replies, strict=True):
                out[n] = _failed(n, r) if isinstance(r, WorkerFailure) else r
        return out

    chain = ([()] if original is None else []) + [(s.name,) for s in SUBSTITUTIONS
                                                  if s.keeps_prediction]  # fmt: skip
    own = sorted((s.name for s in SUBSTITUTIONS if not s.keeps_prediction), key=_longest_first)
    got = run([[(own[0],)], chain] + [[(n,)] for n in own[1:]])
    if original is None:
        first = got[()]
        original = _Original(first.t_window if first.t_window is not None else int(t_new_ns),
                             first.model or config.model)  # fmt: skip
        _replay([first], observers_for)
        base = first.outcome
    else:
        base = Outcome.from_result(original)
    replies = [got[(s.name,)] for s in SUBSTITUTIONS]  # the serial order
    _replay(replies, observers_for)
    not_possible = [{"name": r.names[0], "label": r.label, "why": r.why}
                    for r in replies if r.why is not None]  # fmt: skip
    out = _Trials(base)
    shapes: dict[str, Change] = {}
    for r in replies:
        if r.why is None:
            out.add(r.names, r.label, r.outcome)
            if r.shape is not None:
                shapes[r.names[0]] = r.shape
    if pairs and not _settled(base, out.trials):
        chosen = [names for names, _ in choose_pairs(shapes)]
        got = run([[names] for names in chosen])
        _replay([got[n] for n in chosen], observers_for)
        for names in chosen:
            r = got[names]
            if r.why is not None:  # prepared in the parent's shapes, refused in the worker
                out.late.append({"name": "+".join(names), "label": r.label, "why": r.why})
            else:
                out.add(names, r.label, r.outcome)
    return original, base, out.trials, not_possible + out.late


def _delta(base: Outcome, o: Outcome) -> dict:
    out = {}
    for k in (*ERROR_KEYS, "gravity_deg"):
        a = base.gravity_deg if k == "gravity_deg" else base.errors.get(k)
        b = o.gravity_deg if k == "gravity_deg" else o.errors.get(k)
        out[k] = None if a is None or b is None else b - a
    return out


def _removed(base: Outcome, t: Trial) -> float | None:
    """Share of the original gravity error the trial removes (None without truth)."""
    g0, g = base.gravity_deg, t.gravity_deg
    if g0 is None or g is None or g0 <= 0 or not t.outcome.success:
        return None
    return (g0 - g) / g0


def _settled(base: Outcome, trials: list[Trial]) -> bool:
    """A single substitution already answers: it fixes the failure / removes most error."""
    if not base.success:
        return any(t.outcome.success for t in trials)
    if base.gravity_deg is None:
        return True  # nothing to attribute on a success without truth
    return any((_removed(base, t) or 0.0) >= MOST for t in trials)


def _rank(t: Trial) -> tuple:
    tier = max(CAUSE_TIER.get(c, 1) for c in t.cause.split("+"))
    g = t.gravity_deg
    return (len(t.names), math.inf if g is None else g, tier)


def _cause_text(t: Trial) -> str:
    parts = [CAUSE_TEXT.get(c, c) for c in t.cause.split("+")]
    return parts[0] if len(parts) == 1 else " and ".join(parts) + " together"


def _gravity_change(base: Outcome, t: Trial) -> str:
    g0, g = base.gravity_deg, t.gravity_deg
    if g is None:
        return ""
    if g0 is None:
        return f", gravity {g:.2f}°"
    return f", gravity {g0:.2f}° → {g:.2f}°"


def decide(base: Outcome, trials: list[Trial]) -> tuple[str, tuple[str, ...], str]:
    """(cause, substitution names, verdict text) of the module doc's rule."""
    if not trials:
        return "unattributed", (), "no substitution was possible"
    if not base.success:
        fixed = sorted((t for t in trials if t.outcome.success), key=_rank)
        if fixed:
            best = fixed[0]
            others = [t.label for t in fixed[1:] if len(t.names) == len(best.names)]
            also = f" (also: {', '.join(others)})" if others else ""
            text = (f"explained by {_cause_text(best)}: with {best.label} the attempt "
                    f"succeeds{_gravity_change(base, best)}{also}")  # fmt: skip
            return best.cause, best.names, text
        closest = max(trials, key=lambda t: (STAGE_ORDER.get(t.outcome.category, -1),
                                             -_rank(t)[1]))  # fmt: skip
        return (
            "unexplained",
            (),
            (
                f"not explained by one or two substitutions (still failing {base.reason}); "
                f"closest: {closest.label} ({closest.outcome.check_text()})"
            ),
        )
    if base.gravity_deg is None:
        return "unattributed", (), "success; without ground truth no error to attribute"
    scored = [(r, t) for t in trials if (r := _removed(base, t)) is not None]
    for size in (1, 2):
        best = max((p for p in scored if len(p[1].names) == size), default=None,
                   key=lambda p: p[0])  # fmt: skip
        if best is not None and best[0] >= MOST:
            r, t = best
            return (
                t.cause,
                t.names,
                (
                    f"most of the error is {_cause_text(t)}'s: with {t.label} "
                    f"{100 * r:.0f} % of it goes{_gravity_change(base, t)}"
                ),
            )
    if scored:
        r, t = max(scored, key=lambda p: p[0])
        return (
            "spread",
            (),
            (
                f"success; no one or two substitutions remove most of the error (largest share: "
                f"{t.label}, {100 * max(r, 0.0):.0f} %{_gravity_change(base, t)})"
            ),
        )
    return "spread", (), "success; no substituted attempt succeeded to compare with"


__all__ = [
    "CAUSE_TEXT",
    "SUBSTITUTIONS",
    "Change",
    "Explanation",
    "Outcome",
    "SubstitutionNotPossible",
    "Trial",
    "TrialReply",
    "TrialTask",
    "TruePosesModel",
    "choose_pairs",
    "decide",
    "explain_attempt",
    "explanation_from_dict",
    "noise_free_sequence",
    "prepare_change",
    "run_chain",
    "run_change",
    "run_trial",
    "true_relative_poses",
]
