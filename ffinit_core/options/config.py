"""``InitConfig`` (the attempt-level options and the stage groups), the dataset profiles, the
table built from the groups' fields, and the one resolver (``resolve_config``), the YAML
and ``--set`` readers and ``describe``."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import yaml

from ffinit_core.errors import ConfigError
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
from ffinit_core.options.spec import NAME_OF, OPTIONS, OptionGroup, OptionSpec, opt

#: InitConfig attribute -> group class, in pipeline order.
GROUPS: dict[str, type] = {
    "window": WindowOptions,
    "sampling": SamplingOptions,
    "linear": LinearOptions,
    "ransac": RansacOptions,
    "refine": RefineOptions,
    "klt": KltOptions,
    "accept": AcceptanceOptions,
    "tracker": TrackerOptions,  # issue 13
    "baselines": BaselineOptions,  # issue 13
    "track": TrackOptions,  # issue 12
}

#: Dataset profiles: the defaults of DESIGN.md §5 that differ between TUM-VI and EuRoC.
DATASET_PROFILES: dict[str, dict[str, Any]] = {
    "tumvi": {
        "min_rotation": 10.0,
        "conf_threshold": 1.1,
        "ransac_threshold": 0.03,
        "max_linear_residual": 0.1,
        "smoothness": 100.0,
        "max_reproj_residual": 0.55,
    },
    "euroc": {
        "min_rotation": 5.0,
        "conf_threshold": 1.2,
        "ransac_threshold": 0.01,
        "max_linear_residual": 0.06,
        "smoothness": 30.0,
        "max_reproj_residual": 0.6,
    },
}
#: The profile of sequences from other rigs (their thresholds are TUM-VI's until measured).
DEFAULT_DATASET = "tumvi"


@dataclass(frozen=True)
class InitConfig(OptionGroup):
    """All parameters of one attempt: the attempt-level options and the stage groups.

    Build it with ``resolve_config`` / ``InitConfig.for_dataset``; ``replace(name=value)``
    and ``to_dict()`` use the canonical (flat) names of the table.
    """

    GROUP = ""
    method: str = opt("ff", "initialization method (see the method registry: ff, sc, dongsi, ...)")
    model: str = opt("vggt", "point-map model: emulator profile (perfect, vggt, pi3) or real model")
    seed: int = opt(0, "seed of RANSAC and of the emulator's model errors", lo=0, hi=2**31 - 1)
    bias: str = opt(
        "zero", "IMU bias linearization point: zero (paper) or truth (diagnosis)",
        choices=("zero", "truth"),
    )  # fmt: skip
    dataset: str = opt(
        DEFAULT_DATASET, "dataset profile the thresholds come from",
        choices=tuple(DATASET_PROFILES),
    )  # fmt: skip
    gravity: float = opt(9.81, "gravity magnitude", "m/s^2", lo=0.0, hi=20.0, lo_open=True)
    window: WindowOptions = field(default_factory=WindowOptions)
    sampling: SamplingOptions = field(default_factory=SamplingOptions)
    linear: LinearOptions = field(default_factory=LinearOptions)
    ransac: RansacOptions = field(default_factory=RansacOptions)
    refine: RefineOptions = field(default_factory=RefineOptions)
    klt: KltOptions = field(default_factory=KltOptions)
    accept: AcceptanceOptions = field(default_factory=AcceptanceOptions)
    tracker: TrackerOptions = field(default_factory=TrackerOptions)  # issue 13
    baselines: BaselineOptions = field(default_factory=BaselineOptions)  # issue 13
    track: TrackOptions = field(default_factory=TrackOptions)  # issue 12

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name not in GROUPS:
                spec = OPTIONS[NAME_OF[("", f.name)]]
                object.__setattr__(self, f.name, spec.check(getattr(self, f.name)))
        if not self.method.isidentifier():
            raise ConfigError("method", self.method, "a method name (ff, sc, dongsi, ...)")

    # ------------------------------------------------------------------ flat view
    def get(self, name: str) -> Any:
        """The value of the option ``name`` (canonical name or alias)."""
        spec = OPTIONS[canonical_name(name)]
        holder = getattr(self, spec.group) if spec.group else self
        return getattr(holder, spec.attr)

    def to_dict(self) -> dict[str, Any]:
        """{canonical name: value} in table order (what YAML, params_json and rows use)."""
        return {name: self.get(name) for name in OPTIONS}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> InitConfig:
        """A config from flat names (canonical or alias); unknown names are a ConfigError."""
        per_group: dict[str, dict[str, Any]] = {g: {} for g in GROUPS}
        top: dict[str, Any] = {}
        for key, value in values.items():
            spec = OPTIONS[canonical_name(key)]
            (per_group[spec.group] if spec.group else top)[spec.attr] = value
        groups = {g: GROUPS[g](**kw) for g, kw in per_group.items()}
        return cls(**top, **groups)

    def replace(self, **changes: Any) -> InitConfig:
        """A copy with options changed by flat name, checked."""
        if not changes:
            return self
        merged = self.to_dict()
        for key, value in changes.items():
            merged[canonical_name(key)] = value
        return InitConfig.from_dict(merged)

    @classmethod
    def for_dataset(cls, dataset: str, **overrides: Any) -> InitConfig:
        """Defaults of a dataset profile with overrides applied and checked."""
        return resolve_config(dataset, None, overrides)

    def to_yaml(self) -> str:
        """The options as YAML (flat canonical names): a file ``--config`` reads back."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    @classmethod
    def from_yaml(cls, path: Path | str) -> InitConfig:
        values = read_config_file(path)
        return resolve_config(values.pop("dataset", None), None, values)

    def describe(self) -> str:
        return describe(self)


# ---------------------------------------------------------------------- the table itself
def _build_table() -> tuple[dict[str, OptionSpec], dict[tuple[str, str], str]]:
    table: dict[str, OptionSpec] = {}
    name_of: dict[tuple[str, str], str] = {}
    sources = [("", InitConfig)] + list(GROUPS.items())
    for group, cls in sources:
        for f in fields(cls):
            if group == "" and f.name in GROUPS:
                continue
            m = f.metadata
            name = m.get("name") or f.name
            kind = m.get("kind") or type(f.default)
            spec = OptionSpec(
                name=name,
                group=group,
                attr=f.name,
                kind=kind,
                default=f.default,
                doc=m["doc"],
                unit=m.get("unit", ""),
                lo=m.get("lo"),
                hi=m.get("hi"),
                lo_open=m.get("lo_open", False),
                choices=m.get("choices"),
                optional=f.default is None,
                sweep=m.get("sweep", False),
                aliases=tuple(m.get("aliases", ())),
                step=m.get("step"),
            )
            if name in table:
                raise RuntimeError(f"option {name} is defined twice")  # a programming error
            table[name] = spec
            name_of[(group, f.name)] = name
    return table, name_of


_table, _name_of = _build_table()
OPTIONS.update(_table)
NAME_OF.update(_name_of)
#: alias (and hyphenated spelling) -> canonical name
ALIASES: dict[str, str] = {}
for _spec in OPTIONS.values():
    for _a in (_spec.name.replace("_", "-"), *_spec.aliases):
        ALIASES[_a] = _spec.name
        ALIASES[_a.replace("_", "-")] = _spec.name


def canonical_name(name: str) -> str:
    """The canonical name of an option (given its name, alias or hyphenated spelling)."""
    key = str(name).strip()
    if key in OPTIONS:
        return key
    if key in ALIASES:
        return ALIASES[key]
    raise ConfigError(key, "?", "a known option (see --describe)")


def sweepable() -> list[str]:
    return [n for n, s in OPTIONS.items() if s.sweep]


def parse_assignment(text: str) -> tuple[str, Any]:
    """``NAME=VALUE`` (``--set``) -> (canonical name, checked value)."""
    name, sep, value = str(text).partition("=")
    if not sep or not name.strip():
        raise ConfigError("set", text, "NAME=VALUE (see --describe for the names)")
    key = canonical_name(name)
    return key, OPTIONS[key].parse(value)


def read_config_file(path: Path | str) -> dict[str, Any]:
    """A YAML file of ``name: value`` (canonical names or aliases), each value checked."""
    path = Path(path)
    try:
        values = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError("config", str(path), f"a readable YAML file ({exc})") from exc
    if values is None:
        return {}
    if not isinstance(values, dict):
        raise ConfigError("config", str(path), "a YAML mapping of option: value")
    out = {}
    for key, value in values.items():
        try:
            name = canonical_name(str(key))
            out[name] = OPTIONS[name].check(value)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc.name}", exc.value, exc.expected) from None
    return out


def resolve_config(
    dataset: str | None = None,
    config_file: Path | str | dict | None = None,
    overrides: dict[str, Any] | None = None,
) -> InitConfig:
    """The one resolver: defaults < dataset profile < config file < overrides.

    ``dataset``: the sequence's dataset (a name without a profile uses DEFAULT_DATASET);
    a ``dataset`` option in the file or the overrides wins. ``config_file``: a YAML path or an
    already-read mapping. Every value is checked against the table.
    """
    file_values = (
        dict(config_file) if isinstance(config_file, dict) else
        read_config_file(config_file) if config_file is not None else {}
    )  # fmt: skip
    over = {canonical_name(k): v for k, v in (overrides or {}).items()}
    chosen = over.get("dataset", file_values.get("dataset", dataset))
    if chosen is None or chosen not in DATASET_PROFILES:
        if "dataset" in over or "dataset" in file_values:
            OPTIONS["dataset"].check(chosen)  # a bad explicit choice is an error
        chosen = DEFAULT_DATASET
    values = {**DATASET_PROFILES[chosen], **file_values, **over, "dataset": chosen}
    return InitConfig.from_dict(values)


def describe(config: InitConfig | None = None) -> str:
    """Every option with its value, unit, range, sweepability and meaning, grouped."""
    config = config or InitConfig()
    lines = []
    titles = {"": "attempt", **{g: g for g in GROUPS}}
    for group, title in titles.items():
        doc = (GROUPS[group].__doc__ or "").strip().split("\n")[0] if group else "the attempt"
        lines.append(f"[{title}] {doc}")
        for spec in OPTIONS.values():
            if spec.group != group:
                continue
            value = config.get(spec.name)
            sweep = "sweep" if spec.sweep else ""
            lines.append(
                f"  {spec.flag:24s} {value!r:10} {spec.expected():34s} {sweep:5s} {spec.doc}"
            )
    return "\n".join(lines)
