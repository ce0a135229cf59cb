"""JSON files: written atomically, NaN refused or mapped to null, and canonical bytes for checksums."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import atomic_open


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` as indented JSON (NaN refused: it is not JSON)."""
    text = json.dumps(obj, indent=2, sort_keys=False, allow_nan=False, default=_json_default)
    with atomic_open(path, "w") as handle:
        handle.write(text + "\n")


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def json_safe(value: Any) -> Any:
    """A copy of nested dicts, lists and tuples for :func:`atomic_write_json` with NaN and
    infinities as None (JSON has no NaN) and numpy scalars as Python ones."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def canonical_json(obj: Any) -> bytes:
    """The bytes a checksum of JSON data is taken over: sorted keys, no spaces, as JSON reads
    it back (so the checksum of what was written equals that of what is read)."""
    plain = json.loads(json.dumps(obj, allow_nan=False, default=_json_default))
    return json.dumps(plain, sort_keys=True, separators=(",", ":"), allow_nan=False).encode("utf-8")
