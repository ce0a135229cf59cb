"""The version of the installed leakgym distribution (pyproject.toml is its one source)."""

from __future__ import annotations


def _version() -> str:
    """The installed distribution's version (pyproject.toml is its one source); a source tree
    that is not installed reads pyproject.toml beside the package."""
    from importlib import metadata

    try:
        return metadata.version("leakgym")
    except metadata.PackageNotFoundError:
        import pathlib

        try:
            import tomllib

            with open(pathlib.Path(__file__).resolve().parent.parent / "pyproject.toml", "rb") as handle:
                return str(tomllib.load(handle)["project"]["version"])
        except (ImportError, OSError, KeyError, ValueError):  # tomllib.TOMLDecodeError is a ValueError
            return "0+unknown"


__version__ = _version()
