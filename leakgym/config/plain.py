"""Plain data: key-by-key merges and deep copies of mappings, and conversion to JSON-able data."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping

import numpy as np

from .checks import ConfigError


def merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``override`` merged in key by key: nested mappings merge, anything else
    replaces. Neither argument is changed."""
    merged = dict(base)
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def plain_copy(value: Any) -> Any:
    """A deep copy of nested mappings and lists (leaves shared)."""
    if isinstance(value, Mapping):
        return {k: plain_copy(v) for k, v in value.items()}
    if isinstance(value, list):
        return [plain_copy(v) for v in value]
    return value


def to_plain(value: Any, *, finite: bool = False) -> Any:
    """JSON- and YAML-friendly copy of ``value``: dataclasses and mappings to dicts with str
    keys, tuples to lists, numpy scalars to Python ones. ``finite``: a NaN or infinite float
    raises :class:`ConfigError` (JSON has neither)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_plain(getattr(value, f.name), finite=finite) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): to_plain(v, finite=finite) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_plain(v, finite=finite) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if finite and isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"config value {value!r} is not finite")
    return value
