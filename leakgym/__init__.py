"""leakgym: simulation, Gymnasium environments and learning for in-pipe robotic leak detection.

``import leakgym`` registers the ids of ``leakgym.envs.ENV_TABLE`` with Gymnasium: use
``leakgym/PipeInspection-v4`` (the paper's task: ``leakgym/PaperInspection-v0``);
``gym.make("leakgym:leakgym/PipeInspection-v4")`` works without the import.
"""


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

from .envs.registry import register_envs as _register_envs
from .physics import DrumParams, LumpedDrum
from .simulator import BatchSimulator, SimulatorParams

_register_envs()

__all__ = ["BatchSimulator", "DrumParams", "LumpedDrum", "SimulatorParams", "__version__"]
