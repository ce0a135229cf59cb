"""Strict construction of frozen dataclasses from plain mappings (configs, kwargs), and back.

Unknown keys and wrong types raise :class:`~leakgym.config.checks.ConfigError` naming the
key by its path in the mapping (``training.epochs``); each dataclass's own checks
(:func:`~leakgym.config.checks.validate`) then judge the values.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any, Mapping, TypeVar

from .checks import ConfigError, _is_real, _scalar, require_int
from .plain import to_plain

T = TypeVar("T")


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
        value = _scalar(value)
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
    """JSON-friendly dict of a (nested) dataclass, with tuples as lists (:func:`~.plain.to_plain`)."""
    return to_plain(obj)
