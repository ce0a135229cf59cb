"""The version of the installed leakgym distribution (pyproject.toml is its one source)."""

from __future__ import annotations


def _version() -> str:
    """pyproject.toml's version (its one source): read beside the package in a source tree (an
    editable install's metadata keeps the version it was installed with), else the installed
    distribution's."""
    import pathlib
    from importlib import metadata

    try:
        import tomllib

        with open(pathlib.Path(__file__).resolve().parent.parent / "pyproject.toml", "rb") as handle:
            project = tomllib.load(handle)["project"]
        if project.get("name") == "leakgym":
            return str(project["version"])
    except (ImportError, OSError, KeyError, ValueError):  # tomllib.TOMLDecodeError is a ValueError
        pass
    try:
        return metadata.version("leakgym")
    except metadata.PackageNotFoundError:
        return "0+unknown"


__version__ = _version()
