"""Reading config files: a YAML mapping from a path, with errors that name the file."""

from __future__ import annotations

import os
from typing import Any, Mapping

import yaml

from .checks import ConfigError
from .plain import merge


def load_yaml(path: str | os.PathLike) -> dict[str, Any]:
    """Read a YAML mapping, with errors that name the file.

    A missing ``configs/<kind>/<name>.yaml`` falls back to the copy shipped in the package
    (:func:`leakgym.shipped.resolve_config`), so the README's paths work outside a checkout.
    """
    from ..shipped import resolve_config

    try:
        path = resolve_config(path)
        with open(path, encoding="utf-8") as handle:
            data = yaml.safe_load(handle)
    except FileNotFoundError:
        raise ConfigError(f"config file {os.fspath(path)!r} does not exist") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"config file {os.fspath(path)!r} is not valid YAML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"config file {os.fspath(path)!r} is not UTF-8 text (corrupt or binary?): {exc}") from None
    except OSError as exc:
        raise ConfigError(f"config file {os.fspath(path)!r} cannot be read: {exc.strerror or exc}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"config file {os.fspath(path)!r} must hold a mapping, got {type(data).__name__}")
    return data


def read_mapping(
    config: str | os.PathLike | Mapping[str, Any] | None, what: str, overrides: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """A config mapping from a YAML path, a mapping or None (empty), with nested ``overrides``
    merged in key by key. ``what`` names the config in the error for any other type."""
    if config is None:
        data: dict[str, Any] = {}
    elif isinstance(config, (str, os.PathLike)):
        data = load_yaml(config)
    elif isinstance(config, Mapping):
        data = dict(config)
    else:
        raise ConfigError(f"{what} must be a YAML path or a mapping, got {type(config).__name__}")
    return merge(data, overrides) if overrides else data
