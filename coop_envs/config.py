"""Strict mapping of YAML documents onto typed, frozen dataclasses.

Rules: every key must be a field of the target dataclass (an unknown or misspelled key is an error
naming it and the file); values are checked against the field's type (int, float, bool, str,
tuples of those, nested dataclasses, ``Optional``, ``Literal``; a float must be finite); missing keys
take the field's default. No code is ever evaluated from YAML.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
import numbers
import types
from pathlib import Path
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

import yaml

from coop_envs.errors import ConfigError, UnknownNameError

T = TypeVar("T")

def _config_root() -> Path:
    """The directory of the shipped configs (package ``coop_envs.configs``, repository ``configs/``)."""
    root = importlib.resources.files("coop_envs.configs")
    if not isinstance(root, Path):  # a zipped install; the suite is always installed unzipped
        raise RuntimeError(f"coop_envs.configs: expected a directory on disk, got {root!r}")
    return root


CONFIG_ROOT = _config_root()


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _convert(value: Any, tp: Any, where: str) -> Any:
    """Convert ``value`` to type ``tp`` or raise :class:`ConfigError` naming ``where``."""
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin in (Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(value, arg, where)
            except ConfigError as exc:
                errors.append(exc)
        if len(errors) == 1:  # X | None: X's own error names the field and what it expected
            raise errors[0]
        raise ConfigError(f"{where}: expected {tp}, got {value!r}")
    if origin is Literal:
        if value not in get_args(tp):
            raise ConfigError(f"{where}: expected one of {list(get_args(tp))}, got {value!r}")
        return value
    if origin is tuple:
        args = get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: expected a list, got {type(value).__name__} {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{where}: expected a list of {len(args)} items, got {len(value)}")
        return tuple(_convert(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True)))
    if origin is dict:
        kt, vt = get_args(tp)
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {type(value).__name__}")
        return {_convert(k, kt, where): _convert(v, vt, f"{where}.{k}") for k, v in value.items()}
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        return from_dict(tp, value, where)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected bool, got {type(value).__name__} {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: expected a number, got {type(value).__name__} {value!r}")
        try:
            out = float(value)
        except OverflowError:  # an int beyond the float range
            digits = len(str(value))
            raise ConfigError(f"{where}: expected a finite number, got an integer of {digits} digits") from None
        if not math.isfinite(out):
            raise ConfigError(f"{where}: expected a finite number, got {value!r}")
        return out
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected int, got {type(value).__name__} {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected str, got {type(value).__name__} {value!r}")
        return value
    raise ConfigError(f"{where}: unsupported field type {_type_name(tp)}")


def from_dict(cls: type[T], data: Any, where: str = "") -> T:
    """Build dataclass ``cls`` from a mapping, rejecting unknown keys and ill-typed values."""
    name = where or cls.__name__
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{name}: expected a mapping for {cls.__name__}, got {type(data).__name__}")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(
            f"{name}: unknown key {unknown[0]!r} for {cls.__name__}; valid keys: {sorted(fields)}"
        )
    missing = [k for k, f in fields.items() if k not in data and f.default is dataclasses.MISSING
               and f.default_factory is dataclasses.MISSING]
    if missing:
        raise ConfigError(f"{name}: expected key {missing[0]!r} (required for {cls.__name__}), got keys {sorted(data)}")
    kwargs = {k: _convert(v, hints[k], f"{name}.{k}" if name else k) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        if where and not str(exc).startswith(where):
            raise ConfigError(f"{name}: {exc}") from exc
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{name}: {exc}") from exc


def to_dict(obj: Any) -> Any:
    """Plain-data form (dicts, lists, scalars) of a config dataclass, the inverse of from_dict."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def load_yaml(cls: type[T], path: str | Path) -> T:
    """Load ``path`` (a YAML mapping) into dataclass ``cls``; errors name the file and the key."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError as exc:
        raise ConfigError(f"config file not found: {path}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: expected valid YAML, got: {exc}") from exc
    except (UnicodeDecodeError, IsADirectoryError) as exc:
        raise ConfigError(f"{path}: expected a UTF-8 YAML file, got: {exc}") from exc
    return from_dict(cls, data, str(path))


def load_named(cls: type[T], directory: Path, name_or_path: str | Path, kind: str, pattern: str = "*.yaml") -> T:
    """A config by name (``directory/NAME.yaml``) or by path to a YAML file.

    An unknown name raises UnknownNameError listing the valid names (the stems matching ``pattern``).
    """
    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml"):
        path = directory / f"{name_or_path}.yaml"
        if not path.exists():
            valid = sorted(p.stem for p in directory.glob(pattern))
            raise UnknownNameError(f"unknown {kind} {str(name_or_path)!r}; valid names: {valid}")
    return load_yaml(cls, path)


def replace_nested(obj: T, overrides: dict[str, Any], where: str = "overrides") -> T:
    """Return a copy of dataclass ``obj`` with (possibly nested) fields replaced from a mapping."""
    if not overrides:
        return obj
    base = to_dict(obj)

    def merge(dst: dict[str, Any], src: dict[str, Any], path: str) -> None:
        for k, v in src.items():
            if k not in dst:
                raise ConfigError(f"{path}: unknown key {k!r}; valid keys: {sorted(dst)}")
            if isinstance(v, dict) and isinstance(dst[k], dict):
                merge(dst[k], v, f"{path}.{k}")
            else:
                dst[k] = to_dict(v)

    merge(base, overrides, where)
    return from_dict(type(obj), base, where)


def check_finite(obj: Any, where: str = "") -> None:
    """Raise ConfigError naming the field unless every number of dataclass ``obj`` (nested dataclasses
    and tuples included) is finite: NaN or inf in a parameter must not reach the simulation."""
    for f in dataclasses.fields(obj):
        _check_finite_value(getattr(obj, f.name), f"{where}{f.name}")


def _check_finite_value(value: Any, where: str) -> None:
    if isinstance(value, numbers.Real) and not isinstance(value, bool | int) and not math.isfinite(value):
        raise ConfigError(f"{where}: expected a finite number, got {value!r}")
    if isinstance(value, tuple):
        for i, v in enumerate(value):
            _check_finite_value(v, f"{where}[{i}]")
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        check_finite(value, f"{where}.")


def positive(name: str, value: float) -> None:
    """Raise ConfigError unless ``value`` is finite and > 0 (inf and NaN are rejected)."""
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{name}: expected a positive number, got {value!r}")


def non_negative(name: str, value: float) -> None:
    """Raise ConfigError unless ``value`` is finite and >= 0 (inf and NaN are rejected)."""
    if not (math.isfinite(value) and value >= 0):
        raise ConfigError(f"{name}: expected a non-negative number, got {value!r}")


__all__ = [
    "CONFIG_ROOT",
    "check_finite",
    "from_dict",
    "load_named",
    "load_yaml",
    "non_negative",
    "positive",
    "replace_nested",
    "to_dict",
]
