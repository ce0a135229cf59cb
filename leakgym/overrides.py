"""Command-line ``key.path=value`` overrides (re-exported from :mod:`leakgym.config.overrides`)."""

from .config.overrides import apply_overrides, parse_override, parse_overrides
from .config.plain import plain_copy

__all__ = ["apply_overrides", "parse_override", "parse_overrides", "plain_copy"]
