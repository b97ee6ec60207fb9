"""Errors that name what was wrong: the file, the line and what was expected."""

from __future__ import annotations

from pathlib import Path


class FFInitError(Exception):
    """Base class: a known problem that CLIs report in one line (exit code 2)."""


class DataError(FFInitError):
    """Bad input data: names the file, the line (1-based, or None) and what was expected."""

    def __init__(self, path: Path | str, line: int | None, expected: str, found: str = ""):
        self.path = Path(path)
        self.line = line
        self.expected = expected
        self.found = found
        where = f"{self.path}" + (f", line {line}" if line is not None else "")
        msg = f"{where}: expected {expected}"
        if found:
            msg += f", found {found}"
        super().__init__(msg)


class ConfigError(FFInitError):
    """A bad parameter: names the parameter, the value and what was expected."""

    def __init__(self, name: str, value: object, expected: str):
        self.name = name
        self.value = value
        self.expected = expected
        super().__init__(f"parameter {name}={value!r}: expected {expected}")
