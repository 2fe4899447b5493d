"""Typed configuration: YAML (or dict) -> frozen dataclasses, units in the field names.

`load(cls, data)` builds a dataclass from a mapping, refusing an unknown field, a missing one
without a default, a wrong type or a value out of its declared range with a `ConfigError`
that names the field by its dotted path (`mpcc.weights.contour`). Ranges are declared with
`bounded(default, lo, hi)`. Every service config and the scenario files go through here, so a bad
file is refused at start, not in the middle of a run.
"""
from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml


class ConfigError(ValueError):
    """A configuration or scenario value that is missing, unknown, mistyped or out of range."""

    def __init__(self, path: str, reason: str, source: str = ""):
        self.path = path
        self.reason = reason
        where = f"{source}: " if source else ""
        super().__init__(f"{where}field '{path}': {reason}" if path else f"{where}{reason}")


def bounded(default: Any, lo: float | None = None, hi: float | None = None, **kw):
    """A numeric field with an inclusive range checked on load."""
    meta = {"lo": lo, "hi": hi}
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: default, metadata=meta, **kw)
    return field(default=default, metadata=meta, **kw)


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _convert(value: Any, tp: Any, path: str, meta: dict) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is typing.Union or (origin is not None and str(origin) == "<class 'types.UnionType'>"):
        if value is None and type(None) in args:
            return None
        others = [a for a in args if a is not type(None)]
        if len(others) == 1:
            return _convert(value, others[0], path, meta)
        errors = []
        for a in others:
            try:
                return _convert(value, a, path, meta)
            except ConfigError as exc:
                errors.append(exc.reason)
        raise ConfigError(path, " or ".join(errors))
    if tp is Any:
        return value
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(path, f"expected a mapping, got {type(value).__name__}")
        return load(tp, value, _prefix=path)
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(path, f"expected a list, got {type(value).__name__}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(path, f"expected {len(args)} items, got {len(value)}")
            items = [_convert(v, a, f"{path}[{i}]", meta) for i, (v, a) in enumerate(zip(value, args))]
        else:
            item_tp = args[0] if args else Any
            items = [_convert(v, item_tp, f"{path}[{i}]", meta) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            raise ConfigError(path, f"expected a mapping, got {type(value).__name__}")
        vt = args[1] if len(args) == 2 else Any
        return {str(k): _convert(v, vt, f"{path}.{k}", meta) for k, v in value.items()}
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(path, f"expected true or false, got {value!r}")
        return value
    if tp in (int, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(path, f"expected a number, got {value!r}")
        if tp is int and not float(value).is_integer():
            raise ConfigError(path, f"expected a whole number, got {value!r}")
        value = tp(value)
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(path, f"expected a finite number, got {value!r}")
        lo, hi = meta.get("lo"), meta.get("hi")
        if lo is not None and value < lo:
            raise ConfigError(path, f"{value} is below the minimum {lo}")
        if hi is not None and value > hi:
            raise ConfigError(path, f"{value} is above the maximum {hi}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(path, f"expected text, got {value!r}")
        choices = meta.get("choices")
        if choices and value not in choices:
            raise ConfigError(path, f"{value!r} is not one of {', '.join(choices)}")
        return value
    raise ConfigError(path, f"unsupported field type {_type_name(tp)}")


def choice(default: str, choices: tuple[str, ...]):
    """A text field restricted to `choices`."""
    return field(default=default, metadata={"choices": choices})


def load(cls: type, data: dict | None, *, _prefix: str = "") -> Any:
    """Build dataclass `cls` from `data`, validating every field (ConfigError names it)."""
    data = {} if data is None else data
    if not isinstance(data, dict):
        raise ConfigError(_prefix, f"expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    for k in data:
        if k not in names:
            raise ConfigError(f"{_prefix}.{k}" if _prefix else str(k), "unknown field")
    kwargs = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        path = f"{_prefix}.{f.name}" if _prefix else f.name
        if f.name in data:
            kwargs[f.name] = _convert(data[f.name], hints[f.name], path, dict(f.metadata))
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(path, "missing field")
    obj = cls(**kwargs)
    check = getattr(obj, "validate", None)
    if check is not None:
        check(_prefix)
    return obj


def read_yaml(path: str | Path) -> Any:
    """The parsed contents of a YAML file ({} for an empty one). A file that cannot be read or
    is not valid YAML is a ConfigError naming the file."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ConfigError("", f"cannot read: {exc.strerror}", str(path)) from None
    try:
        return yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise ConfigError("", f"not valid YAML: {exc}", str(path)) from None


def _load_from(cls: type, data: Any, source: str) -> Any:
    """`load(cls, data)` with `source` (the file the data came from) named in an error."""
    try:
        return load(cls, data)
    except ConfigError as exc:
        raise ConfigError(exc.path, exc.reason, source) from None


def load_yaml(cls: type, path: str | Path, *, section: str | None = None) -> Any:
    """Load `cls` from a YAML file (optionally one top-level section of it)."""
    path = Path(path)
    data = read_yaml(path)
    if section is not None:
        if not isinstance(data, dict):
            raise ConfigError("", "expected a mapping at the top", str(path))
        data = data.get(section) or {}
    return _load_from(cls, data, str(path))


def parse_pairs(items: Iterable[str], what: str, form: str = "KEY=VALUE",
                yaml_values: bool = False) -> dict[str, Any]:
    """Command-line `KEY=VALUE` items -> {KEY: VALUE}, both stripped, a later KEY winning; with
    `yaml_values` each VALUE read as YAML (`true`, `10`, `[1, 2]`, text). An item without '='
    or a VALUE that is not YAML is a ConfigError naming the option `what` and its `form`."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(what, f"expected {form}, got {item!r}")
        key = key.strip()
        if not yaml_values:
            out[key] = value.strip()
            continue
        try:
            out[key] = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise ConfigError(what, f"{item!r}: the value is not valid YAML "
                                    f"({getattr(exc, 'problem', None) or exc})") from None
    return out


def to_dict(obj: Any) -> dict:
    """A plain dict of a config dataclass (for JSON output of the configuration used)."""
    return dataclasses.asdict(obj)


@dataclass(frozen=True)
class RobotConfig:
    """The robot of EXPERIMENTS.md: a disc on a second-order unicycle
    (x' = v cos psi, y' = v sin psi, psi' = omega, v' = a)."""

    radius_m: float = bounded(0.325, 0.01, 5.0)
    v_min_mps: float = bounded(0.0, -5.0, 0.0)
    v_max_mps: float = bounded(3.0, 0.0, 20.0)
    accel_min_mps2: float = bounded(-2.0, -20.0, 0.0)
    accel_max_mps2: float = bounded(2.0, 0.0, 20.0)
    omega_max_radps: float = bounded(1.0, 0.0, 10.0)
    brake_accel_mps2: float = bounded(-3.0, -20.0, -0.01)   # emergency braking (watchdog, fallback)


# EXPERIMENTS.md: the straight road, waypoints [m]; the path when nobody gave one
DEFAULT_ROAD_M = ((0.0, 0.0), (25.0, 0.0))


@dataclass(frozen=True)
class WorldConfig:
    """Shared facts of the world every planner works in (EXPERIMENTS.md, Table I)."""

    robot: RobotConfig = field(default_factory=RobotConfig)
    pedestrian_radius_m: float = bounded(0.3, 0.0, 5.0)
    v_ref_mps: float = bounded(2.0, 0.0, 20.0)              # preferred velocity
    control_dt_s: float = bounded(0.05, 0.001, 1.0)         # h
    road_width_m: float = bounded(6.0, 0.1, 100.0)


def load_layered(cls: type, path: str | Path | None, overrides: dict | None = None) -> Any:
    """Load `cls` from a YAML file (None: no file) with `overrides` (top-level fields) on top.

    Overrides go through the same validation as the file, so a bad override is a ConfigError
    naming the field; an override whose value is None is ignored (an option not given).
    """
    data: dict = {}
    source = ""
    if path is not None:
        source = str(path)
        data = read_yaml(path)
        if not isinstance(data, dict):
            raise ConfigError("", "expected a mapping at the top", source)
    data = {**data, **{k: v for k, v in (overrides or {}).items() if v is not None}}
    return _load_from(cls, data, source)
