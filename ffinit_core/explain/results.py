"""The plain results of an explanation: one attempt flattened (``Outcome``), one substituted
attempt (``Trial``), the whole explanation (``Explanation``, ``to_dict`` / back)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from ffinit_core.errors import FFInitError
from ffinit_core.init.metrics import ERROR_KEYS
from ffinit_core.types import finite_or_none


class SubstitutionNotPossible(FFInitError):
    """Raised inside a substituted attempt when the data turn out not to allow it."""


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
            measured=None if f is None else finite_or_none(f.measured),
            threshold=None if f is None else finite_or_none(f.threshold),
            errors={k: finite_or_none((result.errors or {}).get(k)) for k in ERROR_KEYS},
            time_ms=finite_or_none((result.timing_ms or {}).get("total")),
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
    """The explanation of one attempt (see the package doc)."""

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


def _fmt(x: float | None, fmt: str = ".2f") -> str:
    return "–" if x is None else format(x, fmt)
