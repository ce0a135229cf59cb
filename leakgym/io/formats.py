"""Format versions of saved files: what a writer stores and what a reader accepts.

They replace package-version equality: each format has a version, each file stores its version
and the range of reader versions that can read it (:func:`format_block`), and a reader accepts a
file whose version it knows or whose range includes it (:func:`check_format`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ..version import __version__
from .errors import CheckpointError


def format_block(name: str, version: int, readable_by: tuple[int, int]) -> dict[str, Any]:
    """The format fields a writer stores: ``format`` (``"name/version"``), ``format_version``
    and ``format_compatible`` (the oldest and newest reader versions that read this file)."""
    return {"format": f"{name}/{version}", "format_version": version, "format_compatible": list(readable_by)}


def check_format(data: Mapping[str, Any], name: str, version: int, reads: tuple[int, int], where: str) -> int:
    """Check a saved file's format against this reader; return the file's format version.

    A file is read when its format version lies in ``reads`` (the versions this reader knows),
    or when this reader's ``version`` lies in the file's ``format_compatible`` range (a newer
    writer that declares itself readable by this reader). Files from before format versions
    were stored are version 1 (``"name/1"``).

    Raises
    ------
    CheckpointError
        Naming ``where``, the file's format version and the range this reader reads.
    """
    found = data.get("format")
    prefix = f"{name}/"
    if not isinstance(found, str) or not found.startswith(prefix) or not found[len(prefix) :].isdigit():
        raise CheckpointError(f"{where} is not a {name} file (format={found!r})")
    file_version = int(found[len(prefix) :])
    compatible = data.get("format_compatible", [file_version, file_version])
    try:
        low, high = (int(v) for v in compatible)
    except (TypeError, ValueError):
        raise CheckpointError(f"{where} has an invalid format_compatible={compatible!r}") from None
    if reads[0] <= file_version <= reads[1] or low <= version <= high:
        return file_version
    raise CheckpointError(
        f"{where} has format {name}/{file_version} (readable by format versions {low}-{high}); this leakgym "
        f"{__version__} reads {name} format versions {reads[0]}-{reads[1]}: rebuild it from its config"
    )
