"""Field checks: the ``require_*`` functions and checks declared on dataclass fields.

A check is declared once, on its field (``x: float = checked(1.0, POSITIVE)``), and
:func:`validate` runs every declared check of an instance from its ``__post_init__``. Every
error has one style, ``Section.field must be <condition>, got <value>``, so a bad YAML key
or a non-physical parameter is found from the message alone.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence


class ConfigError(ValueError):
    """A configuration or parameter value is unknown, ill-typed or non-physical."""


def _is_real(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _scalar(value: Any) -> Any:
    """A 0-d numpy value as its Python scalar (others unchanged)."""
    if hasattr(value, "item") and getattr(value, "shape", None) == ():
        return value.item()
    return value


def require_finite(name: str, value: Any) -> float:
    """Return ``value`` as float, or raise naming ``name`` if it is not a finite real."""
    value = _scalar(value)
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


def require_range(
    name: str, value: Any, low: float, high: float, *, low_open: bool = False, high_open: bool = False
) -> float:
    """Return ``value`` as float, or raise if it is outside the interval ``[low, high]``
    (open at an end with ``low_open`` / ``high_open``)."""
    value = require_finite(name, value)
    if value < low or value > high or (low_open and value == low) or (high_open and value == high):
        raise ConfigError(
            f"{name} must be in {'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}, got {value!r}"
        )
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
    value = _scalar(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{name} must be an integer, got {value!r} ({type(value).__name__})")
    if minimum is not None and value < minimum:
        raise ConfigError(f"{name} must be >= {minimum}, got {value!r}")
    return int(value)


def require_int_pair(name: str, value: Any, *, minimum: int = 0) -> tuple[int, int]:
    """Return a ``(low, high)`` pair of ints with ``minimum <= low <= high``, or raise."""
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise ConfigError(f"{name} must be a pair [low, high], got {value!r}")
    low = require_int(f"{name}[0]", value[0], minimum=minimum)
    return (low, require_int(f"{name}[1]", value[1], minimum=low))


def require_one_of(name: str, value: Any, options: Sequence[Any]) -> Any:
    """Return ``value`` if it is one of ``options``, or raise listing them."""
    if value not in options:
        raise ConfigError(f"{name} must be one of {', '.join(map(repr, options))}, got {value!r}")
    return value


def require_mapping(name: str, value: Any) -> Mapping[str, Any]:
    """Return ``value`` if it is a mapping, or raise naming ``name``."""
    if not isinstance(value, Mapping):
        raise ConfigError(f"{name} must be a mapping, got {value!r}")
    return value


def require_bool(name: str, value: Any) -> bool:
    """Return ``value`` if it is a bool, or raise naming ``name``."""
    if not isinstance(value, bool):
        raise ConfigError(f"{name} must be true or false, got {value!r}")
    return value


# -- checks declared on fields -----------------------------------------------------------
@dataclass(frozen=True)
class Check:
    """One field's check: ``test(name, value)`` raises :class:`ConfigError` naming ``name``
    and returns the value, which is stored back when ``store`` (intervals become tuples).
    ``optional``: ``None`` passes."""

    test: Callable[[str, Any], Any]
    store: bool = False
    optional: bool = False


FINITE = Check(require_finite)
POSITIVE = Check(require_positive)
NONNEGATIVE = Check(require_nonnegative)
OPTIONAL_POSITIVE = Check(require_positive, optional=True)  # None, or a number > 0
MAPPING = Check(require_mapping)
FRACTION = Check(lambda name, value: require_range(name, value, 0, 1))  # in [0, 1]


def optional(check: Check) -> Check:
    """``check``, with ``None`` also accepted."""
    return Check(check.test, store=check.store, optional=True)


def stored(check: Check) -> Check:
    """``check``, with the value it returns stored back (a number as float, say)."""
    return Check(check.test, store=True, optional=check.optional)


def in_range(low: float, high: float, *, low_open: bool = False, high_open: bool = False) -> Check:
    """The value lies in ``[low, high]`` (open at an end with ``low_open`` / ``high_open``)."""
    return Check(lambda name, value: require_range(name, value, low, high, low_open=low_open, high_open=high_open))


def integer(minimum: int | None = None) -> Check:
    """An int (not a bool), at least ``minimum``."""
    return Check(lambda name, value: require_int(name, value, minimum=minimum))


def one_of(options: Sequence[Any]) -> Check:
    """One of ``options``."""
    return Check(lambda name, value: require_one_of(name, value, options))


def interval(*, positive: bool = False, optional: bool = False) -> Check:
    """A ``[low, high]`` pair with low <= high (stored as a tuple of floats)."""
    return Check(lambda name, value: require_interval(name, value, positive=positive), store=True, optional=optional)


def int_pair(minimum: int = 0) -> Check:
    """A ``[low, high]`` pair of ints, ``minimum <= low <= high`` (stored as a tuple)."""
    return Check(lambda name, value: require_int_pair(name, value, minimum=minimum), store=True)


def each(check: Check) -> Check:
    """Every entry of a list or tuple passes ``check`` (names ``field[i]``)."""
    return Check(lambda name, value: tuple(check.test(f"{name}[{i}]", v) for i, v in enumerate(value)))


def checked(
    default: Any = dataclasses.MISSING, check: Check | None = None, *, default_factory: Any = dataclasses.MISSING
) -> Any:
    """A dataclass field whose ``check`` :func:`validate` runs (``dataclasses.field`` otherwise)."""
    metadata = {"check": check} if check is not None else {}
    return dataclasses.field(default=default, default_factory=default_factory, metadata=metadata)


def validate(obj: Any, section: str | None = None) -> None:
    """Run every check declared on ``obj``'s fields, and refuse non-bools in ``bool`` fields.

    Errors name ``Section.field`` (``section`` defaults to the class name).
    """
    section = section or type(obj).__name__
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        name = f"{section}.{f.name}"
        check = f.metadata.get("check")
        if check is not None:
            if value is None and check.optional:
                continue
            result = check.test(name, value)
            if check.store:
                object.__setattr__(obj, f.name, result)
        elif f.type in ("bool", bool):
            require_bool(name, value)
