"""The verdict: which substitution (or pair) explains the failure, or removes most of the
error of a success (the rule is in the package doc)."""

from __future__ import annotations

import math

from ffinit_core.explain.results import Outcome, Trial
from ffinit_core.init.metrics import ERROR_KEYS

#: Causes in the order of the verdict's tie-break (gravity errors within TIE_DEG, or no
#: truth): what a user can change first.
CAUSE_TIER = {"samples": 0, "ransac": 0, "motion": 0, "biases": 1, "noise": 1, "model": 1}
CAUSE_TEXT = {
    "model": "the model",
    "biases": "the IMU biases",
    "noise": "the IMU noise",
    "samples": "the samples",
    "ransac": "RANSAC",
    "motion": "the motion",
}
#: A substitution "removes most of the error" of a success when it removes this share.
MOST = 0.5
#: Successes whose gravity errors differ by at most this (deg, the table's resolution) fix
#: the failure equally well: the tier decides between them, then the smaller error.
TIE_DEG = 0.01
#: Failure categories in pipeline order (a later one is progress).
STAGE_ORDER = {"obs": 0, "lin": 1, "nl": 2, "cov": 3, "error": -1}


def delta(base: Outcome, o: Outcome) -> dict:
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


def fixes(base: Outcome, t: Trial) -> bool:
    """The rule of a fix: the substituted attempt passes every check AND its gravity error
    falls below the original's (a pass with a larger error is a lucky one, not a fix).
    Where either error is unknown (no truth, or the original stopped before it estimated
    gravity), passing the checks decides."""
    if not t.outcome.success:
        return False
    g0, g = base.gravity_deg, t.gravity_deg
    return g0 is None or g is None or g < g0


def _not_fixes(base: Outcome, trials: list[Trial]) -> str:
    """``; K = 2000 passes the checks but raises the gravity error 1.27° → 12.22°: not a
    fix`` for each such trial (or "")."""
    worse = [t for t in trials if t.outcome.success and not fixes(base, t)]
    return "".join(
        f"; {t.label} passes the checks but raises the gravity error "
        f"{base.gravity_deg:.2f}° → {t.gravity_deg:.2f}°: not a fix"
        for t in worse
    )


def settled(base: Outcome, trials: list[Trial]) -> bool:
    """A single substitution already answers: it fixes the failure / removes most error."""
    if not base.success:
        return any(fixes(base, t) for t in trials)
    if base.gravity_deg is None:
        return True  # nothing to attribute on a success without truth
    return any((_removed(base, t) or 0.0) >= MOST for t in trials)


def _tier(t: Trial) -> int:
    return max(CAUSE_TIER.get(c, 1) for c in t.cause.split("+"))


def _gravity(t: Trial) -> float:
    return math.inf if t.gravity_deg is None else t.gravity_deg


def _rank(t: Trial) -> tuple:
    return (len(t.names), _gravity(t), _tier(t))


def best_fix(fixed: list[Trial]) -> Trial:
    """Of the successes (ranked by ``_rank``), the fewest substitutions, then the smallest
    gravity error, where errors within TIE_DEG of the smallest are a tie that the tier
    breaks (then the error); without truth all tie, and the tier decides."""
    fewest = [t for t in fixed if len(t.names) == len(fixed[0].names)]
    g0 = _gravity(fewest[0])
    tied = [t for t in fewest if _gravity(t) <= g0 + TIE_DEG]
    return min(tied, key=lambda t: (_tier(t), _gravity(t)))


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
    """(cause, substitution names, verdict text) of the package doc's rule."""
    if not trials:
        return "unattributed", (), "no substitution was possible"
    if not base.success:
        fixed = sorted((t for t in trials if fixes(base, t)), key=_rank)
        if fixed:
            best = best_fix(fixed)
            others = [t.label for t in fixed if t is not best and len(t.names) == len(best.names)]
            also = f" (also: {', '.join(others)})" if others else ""
            text = (f"explained by {_cause_text(best)}: with {best.label} the attempt "
                    f"succeeds{_gravity_change(base, best)}{also}"
                    f"{_not_fixes(base, trials)}")  # fmt: skip
            return best.cause, best.names, text
        failing = [t for t in trials if not t.outcome.success] or trials
        closest = max(failing, key=lambda t: (STAGE_ORDER.get(t.outcome.category, -1),
                                             -_rank(t)[1]))  # fmt: skip
        return (
            "unexplained",
            (),
            (
                f"not explained by one or two substitutions (still failing {base.reason}); "
                f"closest: {closest.label} ({closest.outcome.check_text()})"
                f"{_not_fixes(base, trials)}"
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
