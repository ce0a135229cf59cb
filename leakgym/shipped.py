"""Files shipped inside the package: configs (``configs/``), example recordings (``examples/``), pretrained models.

The top-level ``configs/`` and ``examples/`` of the repository are the one source:
``leakgym/configs`` and ``leakgym/examples`` link to them, so an editable install reads the
checkout's files and a wheel carries the same files as package data. Nothing here depends
on the current directory.
"""

from __future__ import annotations

import os
from pathlib import Path

CONFIG_KINDS = ("classifier", "dataset", "env", "policy", "rl_zoo3", "sweep")


def config_dir() -> Path:
    """The folder holding the shipped configs (``env/``, ``dataset/``, ``classifier/``, ``policy/``)."""
    return Path(__file__).resolve().parent / "configs"


def config_path(relative: str | os.PathLike) -> Path:
    """The shipped config ``relative`` (for example ``"dataset/small.yaml"``).

    Raises
    ------
    FileNotFoundError
        Naming the file and the shipped configs that do exist.
    """
    path = config_dir() / relative
    if not path.is_file():
        available = ", ".join(shipped_configs()) or "none"
        raise FileNotFoundError(f"shipped config {os.fspath(relative)!r} does not exist; shipped: {available}")
    return path


def shipped_configs() -> list[str]:
    """Every shipped config, as ``kind/name.yaml`` paths relative to :func:`config_dir`."""
    root = config_dir()
    return sorted(str(p.relative_to(root)) for p in root.glob("*/*.yaml"))


def resolve_config(path: str | os.PathLike) -> Path:
    """A config path as a user wrote it: an existing file wins; otherwise a path of the form
    ``configs/<kind>/<name>.yaml`` (or ``<kind>/<name>.yaml``) names the shipped copy, so
    the README's commands also work outside a checkout."""
    given = Path(path)
    if given.is_file():
        return given
    parts = given.parts
    if parts and parts[0] == "configs":
        parts = parts[1:]
    if len(parts) == 2 and parts[0] in CONFIG_KINDS:
        candidate = config_dir() / parts[0] / parts[1]
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(
        f"config file {os.fspath(path)!r} does not exist (shipped configs: {', '.join(shipped_configs())})"
    )


# The trained models that ship in the package (``leakgym/pretrained/``), each pinned by SHA-256
# in ``leakgym/pretrained/manifest.json`` (written by ``python -m leakgym_agents.ship``); their
# model cards are in ``docs/models.md``.
PRETRAINED = {"classifier": "leaknet.pt", "policy": "ppo.zip"}
MANIFEST = "manifest.json"
MANIFEST_FORMAT = "leakgym.pretrained/1"
_VERIFIED: dict[str, tuple[int, int]] = {}  # path -> (size, mtime_ns) whose hash matched


def pretrained_dir() -> Path:
    """The folder of the shipped models and their manifest."""
    return Path(__file__).resolve().parent / "pretrained"


def read_pretrained_manifest(folder: Path | None = None) -> dict:
    """The shipped models' manifest: ``{"format", "files": {name: {"kind", "sha256", "bytes", ...}}}``.

    Raises
    ------
    CheckpointError
        If it is missing, unreadable or not a manifest, naming the file.
    """
    import json

    from .io.errors import CheckpointError

    path = (folder or pretrained_dir()) / MANIFEST
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CheckpointError(f"the shipped models' manifest {os.fspath(path)!r} is missing") from None
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"the shipped models' manifest {os.fspath(path)!r} is unreadable: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT or not isinstance(data.get("files"), dict):
        raise CheckpointError(f"{os.fspath(path)!r} is not a {MANIFEST_FORMAT} manifest")
    return data


def verify_pretrained(path: Path, manifest: dict | None = None) -> dict:
    """Check a shipped file against its manifest entry and return the entry.

    Raises
    ------
    CheckpointError
        If the file has no entry, or its SHA-256 is not the one the manifest pins (naming the
        file and both hashes).
    """
    from .io.errors import CheckpointError
    from .io.integrity import sha256_file

    manifest = read_pretrained_manifest(path.parent) if manifest is None else manifest
    entry = manifest["files"].get(path.name)
    if not isinstance(entry, dict) or "sha256" not in entry:
        raise CheckpointError(f"shipped model {os.fspath(path)!r} has no entry in {MANIFEST}")
    stat = path.stat()
    if _VERIFIED.get(os.fspath(path)) == (stat.st_size, stat.st_mtime_ns):
        return entry
    actual = sha256_file(path)
    if actual != entry["sha256"]:
        raise CheckpointError(
            f"shipped model {os.fspath(path)!r} has SHA-256 {actual}, its manifest pins {entry['sha256']}: "
            "the file was changed or damaged (reinstall leakgym, or ship it again with python -m leakgym_agents.ship)"
        )
    _VERIFIED[os.fspath(path)] = (stat.st_size, stat.st_mtime_ns)
    return entry


def pretrained_path(kind: str) -> Path:
    """The shipped trained ``kind`` (``"classifier"`` or ``"policy"``), checked against the
    SHA-256 its manifest pins.

    Raises
    ------
    FileNotFoundError
        If this installation carries no such file (a source tree that has not shipped one yet).
    CheckpointError
        If the file does not match its manifest entry (naming the file).
    """
    if kind not in PRETRAINED:
        raise ValueError(f"pretrained kind={kind!r} is unknown; valid: {', '.join(PRETRAINED)}")
    path = pretrained_dir() / PRETRAINED[kind]
    if not path.is_file():
        raise FileNotFoundError(f"this leakgym installation ships no pretrained {kind} ({path} is missing)")
    verify_pretrained(path)
    return path


def example_path(name: str) -> Path:
    """The shipped example recording ``name`` (``"recording_example.csv"``: simulated, see its header).

    Raises
    ------
    FileNotFoundError
        Naming the file and the examples that do exist.
    """
    folder = Path(__file__).resolve().parent / "examples"
    path = folder / name
    if not path.is_file():
        shipped = ", ".join(sorted(p.name for p in folder.glob("*.csv"))) or "none"
        raise FileNotFoundError(f"shipped example {name!r} does not exist; shipped: {shipped}")
    return path


def resolve_example(path: str | os.PathLike) -> Path:
    """A recording path as a user wrote it: an existing file wins; otherwise
    ``examples/<name>`` names the shipped example, so the docs' commands also work outside a
    checkout. Any other path comes back as given (the reader names what is missing)."""
    given = Path(path)
    if given.is_file():
        return given
    if len(given.parts) == 2 and given.parts[0] == "examples":
        try:
            return example_path(given.parts[1])
        except FileNotFoundError:
            pass
    return given
