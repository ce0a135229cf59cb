"""Field validation and strict dataclass construction (re-exported from :mod:`leakgym.config`)."""

from .config.build import from_dict, to_dict
from .config.checks import (
    ConfigError,
    require_finite,
    require_int,
    require_interval,
    require_nonnegative,
    require_positive,
    require_range,
)

__all__ = [
    "ConfigError",
    "from_dict",
    "require_finite",
    "require_int",
    "require_interval",
    "require_nonnegative",
    "require_positive",
    "require_range",
    "to_dict",
]
