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


# The trained models that ship in the package (``leakgym/pretrained/``); each file's
# reproduction command is in ``leakgym/pretrained/README.md``.
PRETRAINED = {"classifier": "leaknet.pt", "policy": "ppo.zip"}


def pretrained_path(kind: str) -> Path:
    """The shipped trained ``kind`` (``"classifier"`` or ``"policy"``).

    Raises
    ------
    FileNotFoundError
        If this installation carries no such file (a source tree that has not shipped one yet).
    """
    if kind not in PRETRAINED:
        raise ValueError(f"pretrained kind={kind!r} is unknown; valid: {', '.join(PRETRAINED)}")
    path = Path(__file__).resolve().parent / "pretrained" / PRETRAINED[kind]
    if not path.is_file():
        raise FileNotFoundError(f"this leakgym installation ships no pretrained {kind} ({path} is missing)")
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
