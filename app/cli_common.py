"""What every ffinit command line shares: the one-line parser, the option-table arguments,
and the launcher that owns the error boundary (evo's ``entry_points.launch`` is the model).

Every ``ffinit-*`` command is ``launch(prog, build_parser, run, argv)``: a known problem
(``FFInitError``: bad data, bad option, bad port...; ``OSError``) is one line on stderr and
exit code 2; Ctrl-C is exit code 130 with what to do next; ``--describe`` prints the option
table. The initializer options come from ``ffinit_core.options``: one flag per option
(``--name``, old spellings as aliases), ``--set NAME=VALUE``, ``--config FILE``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ffinit_core.errors import ConfigError, FFInitError
from ffinit_core.options import (
    OPTIONS,
    OptionSpec,
    describe,
    parse_assignment,
    read_config_file,
    resolve_config,
)

#: argparse dest of an option's flag
DEST = "opt_{}"


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a bad command line in one line (no usage block), exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def _typed(spec: OptionSpec) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        try:
            return spec.parse(text)
        except ConfigError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    parse.__name__ = spec.kind.__name__  # argparse names the type in its messages
    return parse


def add_option_arguments(parser: argparse.ArgumentParser, exclude: tuple[str, ...] = ()) -> None:
    """One flag per option of the table (default None: the resolver decides), aliases as
    extra spellings; ``--set NAME=VALUE``, ``--config FILE`` and ``--describe``."""
    from ffinit_core.methods import method_names

    group = parser.add_argument_group("initializer options (see --describe)")
    for spec in OPTIONS.values():
        if spec.name in exclude:
            continue
        flags = [spec.flag]
        for alias in spec.aliases:
            flag = "--" + alias.replace("_", "-")
            if flag not in flags and alias.lower() != spec.name.lower():
                flags.append(flag)
        kw: dict[str, Any] = {"dest": DEST.format(spec.name), "default": None}
        helptext = f"{spec.doc} ({spec.expected()}; default {spec.default!r})"
        if spec.kind is bool:
            kw["action"] = argparse.BooleanOptionalAction
        elif spec.name == "method":
            kw["choices"] = method_names()
        else:
            kw["type"] = _typed(spec)
            kw["metavar"] = spec.name.upper() if spec.kind is not str else "NAME"
        group.add_argument(*flags, help=helptext.replace("%", "%%"), **kw)
    group.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="any option by its table name (see --describe); repeatable",
    )
    group.add_argument("--config", type=Path, default=None, help="YAML file of options")
    group.add_argument(
        "--describe", action="store_true", help="print every option: default, unit, range"
    )


def option_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """{canonical name: value} from the option flags, then ``--set``; these and the values of
    ``--config`` checked. Call it before a sequence loads: a first load renders the images."""
    if getattr(args, "config", None) is not None:
        read_config_file(args.config)  # a bad file or value: a ConfigError naming it
    out = {}
    for name in OPTIONS:
        value = getattr(args, DEST.format(name), None)
        if value is not None:
            out[name] = value
    for item in getattr(args, "set", None) or ():
        name, value = parse_assignment(item)
        out[name] = value
    return out


def describe_options(args: argparse.Namespace, dataset: str | None = None) -> str:
    """The option table with the values this command line resolves to."""
    overrides = option_overrides(args)
    return describe(resolve_config(dataset, getattr(args, "config", None), overrides))


def launch(
    prog: str,
    build_parser: Callable[[], argparse.ArgumentParser],
    run: Callable[[argparse.Namespace], int | None],
    argv: list[str] | None = None,
    *,
    on_interrupt: str = "",
) -> int:
    """Parse, run, and turn known problems into one line + exit code (module doc)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse printed --help (0) or its one line (2)
        return int(exc.code or 0)
    try:
        if getattr(args, "describe", False):
            print(describe_options(args))
            return 0
        return int(run(args) or 0)
    except FFInitError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        hint = f"; {on_interrupt}" if on_interrupt else ""
        print(f"{prog}: interrupted{hint}", file=sys.stderr)
        return 130


def add_engine_arguments(parser: argparse.ArgumentParser) -> None:
    """``--engine local|ray``, ``--ray-address``, ``--max-retries`` (docs/cluster.md)."""
    group = parser.add_argument_group("where the work runs (docs/cluster.md)")
    group.add_argument(
        "--engine",
        choices=("local", "ray"),
        default="local",
        help="local: this machine (default); ray: a Ray cluster (pip install ffinit[cluster])",
    )
    group.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDR",
        help="auto (the cluster this node belongs to), HOST:6379 or ray://HOST:10001; "
        "default: start a Ray instance on this machine for the run",
    )
    group.add_argument(
        "--max-retries",
        type=int,
        default=3,
        help="Ray: retries of a task whose worker died (3)",
    )


def make_engine(args: argparse.Namespace, jobs: int | None = None) -> Any:
    """The engine the flags ask for (a context manager: ``with make_engine(args) as e``)."""
    from ffinit_core.eval.engine import LocalEngine, RayEngine

    if args.engine == "ray":
        return RayEngine(args.ray_address, jobs=jobs, max_retries=args.max_retries)
    if args.ray_address is not None:
        raise ConfigError("ray-address", args.ray_address, "--engine ray with it")
    return LocalEngine(1 if jobs is None else jobs)
