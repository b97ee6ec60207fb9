"""The method registry: every initialization method, by the name users type.

Adding a method is one new module in this package defining ``METHOD`` (see base.Method) and
one line below. The CLIs (``--method``, ``--methods``), the panel's selector, the compare
table and the evaluation list what is here.
"""

from __future__ import annotations

from ffinit_core.errors import ConfigError
from ffinit_core.methods import dep_ab, dep_const, dongsi, ff, lc, sc
from ffinit_core.methods.base import AttemptContext, Method, Stop

METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        ff.METHOD,
        sc.METHOD,
        dongsi.METHOD,
        lc.METHOD,
        dep_ab.METHOD,
        dep_const.METHOD,
    )
}


def method_names() -> tuple[str, ...]:
    return tuple(METHODS)


def get_method(name: str) -> Method:
    """The registered method ``name``; ConfigError listing the registered ones otherwise."""
    if name not in METHODS:
        raise ConfigError("method", name, f"one of {', '.join(METHODS)}")
    return METHODS[name]


def label(name: str) -> str:
    """How tables name a method (its own name when it is not registered)."""
    return METHODS[name].label if name in METHODS else name


__all__ = ["METHODS", "AttemptContext", "Method", "Stop", "get_method", "label", "method_names"]
