"""The substitutions: each ingredient of an attempt replaced by its ideal (the table in the
package doc), prepared for one attempt (``Case``) as a ``Change``, or the reason the data do
not allow it; two at once (``combine``) and the pairs tried when no single one answers."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ffinit_core.explain.ideal import TruePosesModel, noise_free_sequence
from ffinit_core.methods import get_method
from ffinit_core.options import OPTIONS, InitConfig
from ffinit_core.session import InitializerSession, PredictionMemo
from ffinit_core.types import NS_PER_S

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
    if not get_method(case.config.method).samples_point_maps:
        return f"{case.config.method} samples no point maps"
    k_max = int(OPTIONS["K"].hi)
    if case.config.sampling.K >= k_max:
        return f"K is already the option's maximum ({k_max})"
    return Change(f"K = {k_max} samples", {"K": k_max})


def _sub_ransac(case: Case) -> Change | str:
    if not get_method(case.config.method).samples_point_maps:
        return f"{case.config.method} runs no RANSAC"
    on = case.config.ransac.enabled
    return Change("RANSAC off" if on else "RANSAC on", {"ransac": not on})


def _sub_ransac_iterations(case: Case) -> Change | str:
    if not get_method(case.config.method).samples_point_maps:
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
