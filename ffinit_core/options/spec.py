"""One row of the option table (``OptionSpec``: name, unit, doc, default, range or choices;
checking, parsing and clamping a value), the field that declares one (``opt``), and the
table the rows are registered in (``OPTIONS``, filled once by ``options.config`` from the
groups' fields), which every group checks its fields against when it is built."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

from ffinit_core.errors import ConfigError

_TRUE = ("true", "1", "yes", "on")
_FALSE = ("false", "0", "no", "off")


@dataclass(frozen=True)
class OptionSpec:
    """One row of the option table (built from the field metadata of the groups)."""

    name: str  # canonical name
    group: str  # InitConfig attribute holding it ("" for the attempt-level options)
    attr: str  # field name in the group's dataclass
    kind: type  # int, float, bool or str
    default: Any
    doc: str
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False  # lo excluded (a positive value)
    choices: tuple[str, ...] | None = None
    optional: bool = False  # None allowed ("none" on the command line)
    sweep: bool = False
    aliases: tuple[str, ...] = ()
    step: float | None = None  # UI step

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")

    def expected(self) -> str:
        """What a valid value looks like, in words (for every error message)."""
        if self.choices is not None:
            text = "one of " + ", ".join(self.choices)
        elif self.kind is str:
            text = "a name"
        elif self.kind is bool:
            text = "true or false"
        else:
            noun = "an integer" if self.kind is int else "a number"
            if self.lo is None and self.hi is None:
                text = noun
            elif self.hi is None:
                text = f"{noun} {'>' if self.lo_open else '>='} {_g(self.lo)}"
            else:
                left = "(" if self.lo_open else "["
                text = f"{noun} in {left}{_g(self.lo)}, {_g(self.hi)}]"
        if self.unit:
            text += f" [{self.unit}]"
        return text + (" or none" if self.optional else "")

    def parse(self, text: str) -> Any:
        """A command-line / --set string to a checked value."""
        s = str(text).strip()
        if self.optional and s.lower() in ("none", "null", ""):
            return None
        if self.kind is bool:
            if s.lower() in _TRUE:
                return True
            if s.lower() in _FALSE:
                return False
            raise ConfigError(self.name, text, self.expected())
        if self.kind is str:
            return self.check(s)
        try:
            number = float(s)
        except ValueError:
            raise ConfigError(self.name, s, self.expected()) from None
        try:
            return self.check(number)
        except ConfigError:
            shown = int(number) if number.is_integer() else number
            raise ConfigError(self.name, shown, self.expected()) from None

    def check(self, value: Any) -> Any:
        """A typed value (YAML, Python, the panel) checked against the table; returns it cast."""
        if value is None:
            if self.optional:
                return None
            raise ConfigError(self.name, value, self.expected())
        if self.kind is bool:
            if isinstance(value, bool):
                return value
            if isinstance(value, str) and value.lower() in _TRUE + _FALSE:
                return value.lower() in _TRUE
            raise ConfigError(self.name, value, self.expected())
        if self.kind is str:
            if not isinstance(value, str) or (self.choices and value not in self.choices):
                raise ConfigError(self.name, value, self.expected())
            return value
        if isinstance(value, bool) or not isinstance(value, int | float):
            try:
                value = float(value)  # numpy scalars, numeric strings from YAML
            except (TypeError, ValueError):
                raise ConfigError(self.name, value, self.expected()) from None
        v = float(value)
        if not math.isfinite(v):
            raise ConfigError(self.name, value, self.expected())
        if self.kind is int:
            if v != int(v):
                raise ConfigError(self.name, value, self.expected())
            v = int(v)
        below = self.lo is not None and (v <= self.lo if self.lo_open else v < self.lo)
        if below or (self.hi is not None and v > self.hi):
            raise ConfigError(self.name, value, self.expected())
        return v

    def bounds(self) -> tuple[float | None, float | None]:
        """The range a control offers: the option's, an open lower bound moved in by one
        step (the UI step, else 1 for an integer, 1e-6)."""
        lo, hi = self.lo, self.hi
        if lo is not None and self.lo_open:
            lo = lo + (self.step or (1 if self.kind is int else 1e-6))
        return lo, hi

    def nearest(self, value: Any) -> Any:
        """The valid value nearest a number outside the range: the nearer end of
        ``bounds()``, rounded for an integer option; a ConfigError when there is none (a
        value that is not a finite number, an option that is not a number)."""
        if self.kind not in (int, float):
            raise ConfigError(self.name, value, self.expected())
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ConfigError(self.name, value, self.expected()) from None
        if not math.isfinite(v):
            raise ConfigError(self.name, value, self.expected())
        lo, hi = self.bounds()
        if lo is not None:
            v = max(v, lo)
        if hi is not None:
            v = min(v, hi)
        return self.check(int(round(v)) if self.kind is int else v)


def _g(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e12 else f"{x:g}"


def opt(
    default: Any,
    doc: str,
    unit: str = "",
    *,
    name: str | None = None,
    kind: type | None = None,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    choices: tuple[str, ...] | None = None,
    sweep: bool = False,
    aliases: tuple[str, ...] = (),
    step: float | None = None,
) -> Any:
    """A dataclass field that is a row of the option table."""
    meta = {
        "doc": doc,
        "unit": unit,
        "name": name,
        "kind": kind,
        "lo": lo,
        "hi": hi,
        "lo_open": lo_open,
        "choices": choices,
        "sweep": sweep,
        "aliases": aliases,
        "step": step,
    }
    return field(default=default, metadata=meta)


#: The option table: canonical name -> row, in table order; (group, field) -> canonical
#: name. Filled once by options.config (``register``) when the package is imported.
OPTIONS: dict[str, OptionSpec] = {}
NAME_OF: dict[tuple[str, str], str] = {}


class OptionGroup:
    """Checks every field against the table when a group is built."""

    GROUP = ""

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            spec = OPTIONS[NAME_OF[(self.GROUP, f.name)]]
            object.__setattr__(self, f.name, spec.check(getattr(self, f.name)))
