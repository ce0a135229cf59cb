"""Reading config files: a YAML mapping from a path, with errors that name the file."""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import yaml

from .checks import ConfigError
from .plain import merge
from ..shipped import resolve_config


class DuplicateKeyError(yaml.YAMLError):
    """A YAML mapping gives one key twice."""

    def __init__(self, key: Any, first: int, again: int) -> None:
        super().__init__(f"the key {key!r} is given twice: on line {first} and again on line {again}")
        self.key, self.first, self.again = key, first, again


class UniqueKeyLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a key given twice in one mapping (plain YAML keeps
    the last one silently, so a pasted block would override an earlier setting unseen)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            line = key_node.start_mark.line + 1
            try:
                first = seen.get(key)
            except TypeError:  # an unhashable key: the base class reports it
                continue
            if first is not None:
                raise DuplicateKeyError(key, first, line)
            seen[key] = line
        return super().construct_mapping(node, deep=deep)


def safe_load(stream: Any) -> Any:
    """``yaml.safe_load`` that refuses duplicate keys (:class:`UniqueKeyLoader`)."""
    return yaml.load(stream, Loader=UniqueKeyLoader)


def load_yaml(path: str | os.PathLike) -> dict[str, Any]:
    """Read a YAML mapping, with errors that name the file.

    A missing ``configs/<kind>/<name>.yaml`` falls back to the copy shipped in the package
    (:func:`leakgym.shipped.resolve_config`), so the README's paths work outside a checkout.
    """

    try:
        path = resolve_config(path)
        with open(path, encoding="utf-8") as handle:
            data = safe_load(handle)
    except FileNotFoundError:
        raise ConfigError(f"config file {os.fspath(path)!r} does not exist") from None
    except DuplicateKeyError as exc:
        raise ConfigError(f"config file {os.fspath(path)!r}: {exc}; remove one of them") from None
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
