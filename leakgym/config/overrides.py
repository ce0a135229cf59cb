"""Command-line ``key.path=value`` overrides (``--set``), parsed one way for every command."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import yaml

from .checks import ConfigError
from .files import safe_load
from .plain import plain_copy


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"a.b=value"`` -> ``(["a", "b"], value)``, the value read as YAML.

    YAML 1.1 reads ``1e-3`` (no dot) as a string; on a command line it means a number, so
    a string that parses as a finite float becomes one (``nan``, ``inf`` and ``infinity``
    stay strings, which a numeric field then refuses).
    """
    if "=" not in text:
        raise ConfigError(f"override {text!r} must look like key=value (for example training.epochs=5)")
    key, raw = text.split("=", 1)
    path = key.strip().split(".")
    if not all(path):
        raise ConfigError(f"override {text!r} has an empty key")
    try:
        value = safe_load(raw) if raw.strip() else None
    except yaml.YAMLError as exc:
        raise ConfigError(f"override {text!r}: the value is not valid YAML: {exc}") from None
    if isinstance(value, str):
        try:
            number = float(value)
        except ValueError:
            pass
        else:
            if math.isfinite(number):  # "nan", "inf", "infinity" stay strings
                value = number
    return path, value


def apply_overrides(block: Mapping[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """A copy of ``block`` with each ``key.path=value`` set (nested mappings are created)."""
    block = plain_copy(block)
    for text in overrides:
        path, value = parse_override(text)
        node = block
        for depth, key in enumerate(path[:-1]):
            child = node.get(key)
            if child is None:
                child = node[key] = {}
            if not isinstance(child, dict):
                where = ".".join(path[: depth + 1])
                raise ConfigError(f"override {text!r}: {where} is {child!r}, not a mapping")
            node = child
        node[path[-1]] = value
    return block


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``["training.epochs=5", "model.hidden=64"]`` -> the nested mapping they describe."""
    return apply_overrides({}, items)
