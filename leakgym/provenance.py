"""What a result needs to be replayed bit for bit: the provenance block.

:func:`provenance` is the block every run record, checkpoint, dataset manifest and
evaluation stores: the package version, the env id, its implementation options and the
digest of the physics sources (the one :mod:`leakgym.physics.cache_guard` keys numba's cache
on). The format versions of saved files are in :mod:`leakgym.io.formats`.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any

from .version import __version__


@lru_cache(maxsize=1)
def physics_digest() -> str:
    """SHA-256 of the names and contents of ``leakgym/physics/*.py`` (computed once per process)."""
    from .physics.cache_guard import sources_digest

    return sources_digest(Path(__file__).resolve().parent / "physics")


def provenance(env_id: str | None = None, config: Any = None) -> dict[str, Any]:
    """The replay block of a result.

    Parameters
    ----------
    env_id : str, optional
        The registered id it ran on (``leakgym.envs.ENV_IDS``).
    config : InspectionConfig or SimulatorParams, optional
        Its resolved configuration, whose implementation options are recorded.

    Returns
    -------
    dict
        ``leakgym_version``, ``env_id`` (or None), ``implementation_options`` (dotted keys;
        empty without a config) and ``physics_digest``.
    """
    from .envs.registry import env_info, implementation_options

    if env_id is not None:
        env_info(env_id)  # refuses an unknown id by name
    return {
        "leakgym_version": __version__,
        "env_id": env_id,
        "implementation_options": implementation_options(config) if config is not None else {},
        "physics_digest": physics_digest(),
    }


def detector_sha256(spec: Any) -> str | None:
    """SHA-256 of the checkpoint file a detector spec loads (None for a detector without one)."""
    from .detectors.factory import detector_file
    from .io.integrity import sha256_file

    path = detector_file(spec)
    return None if path is None else sha256_file(path)
