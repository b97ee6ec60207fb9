"""The option table: every parameter of an initialization attempt, in per-stage groups.

One table (OpenVINS ``InertialInitializerOptions`` is the model): each option is a field of a
frozen per-stage group and carries its canonical **name** (the one name users type:
``--name`` on every CLI, ``--set name=value``, YAML keys, sweep names, ``params_json`` in
Rerun), unit, doc, default, valid range or choices, and whether it can be swept. Everything
else (argparse options, ``--describe``, the viser controls, sweeps) is generated from it.

``resolve_config(dataset, config_file, overrides)`` is the one resolver: defaults, then the
dataset profile of the sequence (``DATASET_PROFILES``), then a YAML file, then overrides.
A value out of range is a ``ConfigError`` naming the option and the range, wherever it
came from. Old spellings (``window_s``, ``grid_n``, ``ransac_thr``, ...) are aliases.

Python code reads the groups: ``cfg.window.window_s``, ``cfg.sampling.K``,
``cfg.ransac.iterations``; stages take the whole ``InitConfig`` (KLT takes ``cfg.klt``).

The package, along its seams: ``spec`` (one row: ``OptionSpec``, checking, parsing and
clamping a value; the table ``OPTIONS`` the rows are registered in), ``groups`` (the
per-stage groups, whose fields are the rows), ``config`` (``InitConfig``, the dataset
profiles, the resolver, ``describe``).
"""

from ffinit_core.options.config import (
    ALIASES,
    DATASET_PROFILES,
    DEFAULT_DATASET,
    GROUPS,
    InitConfig,
    canonical_name,
    describe,
    parse_assignment,
    read_config_file,
    resolve_config,
    sweepable,
)
from ffinit_core.options.groups import (
    AcceptanceOptions,
    BaselineOptions,
    KltOptions,
    LinearOptions,
    RansacOptions,
    RefineOptions,
    SamplingOptions,
    TrackerOptions,
    TrackOptions,
    WindowOptions,
)
from ffinit_core.options.spec import OPTIONS, OptionSpec

__all__ = [
    "ALIASES",
    "DATASET_PROFILES",
    "DEFAULT_DATASET",
    "GROUPS",
    "OPTIONS",
    "AcceptanceOptions",
    "BaselineOptions",
    "InitConfig",
    "KltOptions",
    "LinearOptions",
    "OptionSpec",
    "RansacOptions",
    "RefineOptions",
    "SamplingOptions",
    "TrackOptions",
    "TrackerOptions",
    "WindowOptions",
    "canonical_name",
    "describe",
    "parse_assignment",
    "read_config_file",
    "resolve_config",
    "sweepable",
]
