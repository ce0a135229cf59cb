"""Field validation and strict dataclass construction from plain dicts (configs, kwargs).

Every error names the offending field and value, so a bad YAML key or a non-physical
parameter is found from the message alone.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any, Mapping, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration or parameter value is unknown, ill-typed or non-physical."""


def _is_real(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def require_finite(name: str, value: Any) -> float:
    """Return ``value`` as float, or raise naming ``name`` if it is not a finite real."""
    if hasattr(value, "item") and getattr(value, "shape", None) == ():
        value = value.item()
    if not _is_real(value):
        raise ConfigError(f"{name} must be a real number, got {value!r} ({type(value).__name__})")
    if not math.isfinite(value):
        raise ConfigError(f"{name} must be finite, got {value!r}")
    return float(value)


def require_positive(name: str, value: Any) -> float:
    """Return ``value`` as float, or raise if it is not finite and > 0."""
    value = require_finite(name, value)
    if value <= 0.0:
        raise ConfigError(f"{name} must be > 0, got {value!r}")
    return value


def require_nonnegative(name: str, value: Any) -> float:
    """Return ``value`` as float, or raise if it is not finite and >= 0."""
    value = require_finite(name, value)
    if value < 0.0:
        raise ConfigError(f"{name} must be >= 0, got {value!r}")
    return value


def require_range(name: str, value: Any, low: float, high: float) -> float:
    """Return ``value`` as float, or raise if it is outside the closed interval [low, high]."""
    value = require_finite(name, value)
    if not low <= value <= high:
        raise ConfigError(f"{name} must be in [{low}, {high}], got {value!r}")
    return value


def require_interval(name: str, value: Any, *, positive: bool = False) -> tuple[float, float]:
    """Return a ``(low, high)`` pair with low <= high, or raise naming ``name``."""
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise ConfigError(f"{name} must be a pair [low, high], got {value!r}")
    check = require_positive if positive else require_finite
    low, high = check(f"{name}[0]", value[0]), check(f"{name}[1]", value[1])
    if low > high:
        raise ConfigError(f"{name} must have low <= high, got {value!r}")
    return (low, high)


def require_int(name: str, value: Any, *, minimum: int | None = None) -> int:
    """Return ``value`` as int (bools refused), or raise naming ``name``."""
    if hasattr(value, "item") and getattr(value, "shape", None) == ():
        value = value.item()
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{name} must be an integer, got {value!r} ({type(value).__name__})")
    if minimum is not None and value < minimum:
        raise ConfigError(f"{name} must be >= {minimum}, got {value!r}")
    return int(value)


def _coerce(name: str, annotation: Any, value: Any) -> Any:
    """Check ``value`` against a field annotation, converting lists to tuples and ints to floats."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if annotation is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for option in args:
            if option is type(None):
                continue
            try:
                return _coerce(name, option, value)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{name}: unsupported value {value!r}")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{name} must be a list, got {value!r} ({type(value).__name__})")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(f"{name}[{i}]", args[0], v) for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{name} must have {len(args)} entries, got {value!r}")
        return tuple(_coerce(f"{name}[{i}]", a, v) for i, (a, v) in enumerate(zip(args, value)))
    if annotation is float:
        if hasattr(value, "item") and getattr(value, "shape", None) == ():
            value = value.item()
        if not _is_real(value):
            raise ConfigError(f"{name} must be a number, got {value!r} ({type(value).__name__})")
        return float(value)
    if annotation is int:
        return require_int(name, value)
    if annotation is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{name} must be true or false, got {value!r}")
        return value
    if annotation is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name} must be a string, got {value!r}")
        return value
    if dataclasses.is_dataclass(annotation):
        if isinstance(value, annotation):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{name} must be a mapping, got {value!r}")
        return from_dict(annotation, value, prefix=f"{name}.")
    return value


def from_dict(cls: type[T], data: Mapping[str, Any] | None, *, prefix: str = "") -> T:
    """Build the frozen dataclass ``cls`` from ``data``, refusing unknown keys and wrong types.

    Nested dataclass fields accept nested mappings. Missing keys keep their defaults, and the
    dataclass's own ``__post_init__`` then checks physical validity.
    """
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{prefix or cls.__name__} must be a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(
            f"unknown key(s) {', '.join(prefix + k for k in unknown)} for {cls.__name__}; "
            f"valid keys: {', '.join(sorted(fields))}"
        )
    kwargs = {key: _coerce(prefix + key, hints[key], value) for key, value in data.items()}
    return cls(**kwargs)


def to_dict(obj: Any) -> dict[str, Any]:
    """JSON-friendly dict of a (nested) dataclass, with tuples as lists."""

    def convert(value: Any) -> Any:
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            return {f.name: convert(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, (tuple, list)):
            return [convert(v) for v in value]
        return value

    return convert(obj)
