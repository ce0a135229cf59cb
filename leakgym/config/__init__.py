"""One config system: read YAML, merge mappings, apply ``--set`` overrides, check fields, convert to plain data.

Every config of the project (environment, dataset, classifier, speed policy, sweep) goes
through these functions, so a path, a merge, an override and an error read the same
everywhere:

- :mod:`.files`: :func:`load_yaml`, :func:`read_mapping` (a path, a mapping or None);
- :mod:`.plain`: :func:`merge` (key by key), :func:`plain_copy`, :func:`to_plain`;
- :mod:`.overrides`: :func:`parse_override`, :func:`apply_overrides`, :func:`parse_overrides`;
- :mod:`.checks`: :class:`ConfigError`, the ``require_*`` functions, and checks declared on
  dataclass fields (:func:`checked`, run by :func:`validate`);
- :mod:`.build`: :func:`from_dict` (strict dataclass from a mapping) and :func:`to_dict`.
"""

from .build import from_dict, to_dict
from .checks import (
    FINITE,
    FRACTION,
    MAPPING,
    NONNEGATIVE,
    OPTIONAL_POSITIVE,
    POSITIVE,
    Check,
    ConfigError,
    checked,
    each,
    in_range,
    int_pair,
    integer,
    interval,
    one_of,
    optional,
    require_bool,
    require_finite,
    require_int,
    require_int_pair,
    require_mapping,
    require_interval,
    require_nonnegative,
    require_one_of,
    require_positive,
    require_range,
    stored,
    validate,
)
from .files import load_yaml, read_mapping
from .overrides import apply_overrides, parse_override, parse_overrides
from .plain import merge, plain_copy, to_plain

__all__ = [
    "FINITE",
    "FRACTION",
    "MAPPING",
    "NONNEGATIVE",
    "OPTIONAL_POSITIVE",
    "POSITIVE",
    "Check",
    "ConfigError",
    "apply_overrides",
    "checked",
    "each",
    "from_dict",
    "in_range",
    "int_pair",
    "integer",
    "interval",
    "load_yaml",
    "merge",
    "one_of",
    "optional",
    "parse_override",
    "parse_overrides",
    "plain_copy",
    "read_mapping",
    "require_bool",
    "require_finite",
    "require_int",
    "require_int_pair",
    "require_mapping",
    "require_interval",
    "require_nonnegative",
    "require_one_of",
    "require_positive",
    "require_range",
    "stored",
    "to_dict",
    "to_plain",
    "validate",
]
