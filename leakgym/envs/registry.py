"""The registered environment ids: the task and settings each names, its status, and registration.

Ids mean tasks (Gymnasium's advice): ``-vN`` counts versions of one task, and a change that
only alters rounding (kernel layout, normal generator, padding for batch invariance) is an
implementation option, not a new version. Two tasks are registered:

* ``leakgym/PipeInspection-v4``, the recommended id: the inspection task (v1's physics,
  observation and reward timing) with the fastest implementation options.
* ``leakgym/PaperInspection-v0``: the task of the paper (raw force windows, 20 ms actions,
  the paper's physics).

The older ids of the inspection task (``-v1`` to ``-v3``) are the same task with other
implementation options, and ``leakgym/PipeInspection-v0`` is the paper's task under its old
name. They are kept for reproducibility until 0.3.0: each plays its old episodes bit for bit,
and ``gym.make`` of one says once per process which id and options replace it.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from ..config.checks import ConfigError

RECOMMENDED_ENV_ID = "leakgym/PipeInspection-v4"
PAPER_ENV_ID = "leakgym/PaperInspection-v0"
REMOVED_IN = "0.3.0"

# The settings that change only the rounding of results, never the task; dotted
# ``section.field`` names of ``InspectionConfig``.
IMPLEMENTATION_OPTIONS = ("episode.batch_invariant", "noise.normal_generator", "timing.kernel_layout")

_FAST = {
    "episode.batch_invariant": True,
    "noise.normal_generator": "ziggurat",
    "timing.kernel_layout": "robots_innermost",
}
_PLAIN = {"episode.batch_invariant": False, "noise.normal_generator": "box_muller", "timing.kernel_layout": "per_robot"}


@dataclass(frozen=True)
class EnvIdInfo:
    """One registered id.

    Attributes
    ----------
    env_id : str
        The Gymnasium id.
    task : {"inspection", "paper"}
        The task it poses (spaces, dynamics, reward, scenario distribution).
    version : str
        The settings it starts from (``build_config(version=...)``, ``configs/env/<version>.yaml``).
    status : {"recommended", "kept for reproducibility"}
        Recommended ids raise no warning; the others are deprecated aliases.
    replacement : str
        The recommended id of its task (itself for a recommended id).
    options : dict
        Its implementation options, dotted keys: passed to ``replacement`` they reproduce its bits.
    summary : str
        What it is, in one line.
    """

    env_id: str
    task: str
    version: str
    status: str
    replacement: str
    options: Mapping[str, Any] = field(default_factory=dict)
    summary: str = ""

    @property
    def deprecated(self) -> bool:
        return self.status != "recommended"

    def option_kwargs(self) -> dict[str, dict[str, Any]]:
        """:attr:`options` as ``gym.make`` keyword sections, e.g. ``{"noise": {"normal_generator": ...}}``."""
        return option_sections(self.options)


ENV_TABLE: tuple[EnvIdInfo, ...] = (
    EnvIdInfo(
        RECOMMENDED_ENV_ID,
        "inspection",
        "v4",
        "recommended",
        RECOMMENDED_ENV_ID,
        _FAST,
        "the inspection task; batch-invariant, ziggurat normals, robots-innermost kernel",
    ),
    EnvIdInfo(
        PAPER_ENV_ID,
        "paper",
        "v0",
        "recommended",
        PAPER_ENV_ID,
        _PLAIN,
        "the paper's task: raw force windows, 20 ms actions, the paper's physics",
    ),
    EnvIdInfo(
        "leakgym/PipeInspection-v3",
        "inspection",
        "v3",
        "kept for reproducibility",
        RECOMMENDED_ENV_ID,
        {**_FAST, "timing.kernel_layout": "per_robot"},
        "the inspection task with the per-robot kernel",
    ),
    EnvIdInfo(
        "leakgym/PipeInspection-v2",
        "inspection",
        "v2",
        "kept for reproducibility",
        RECOMMENDED_ENV_ID,
        {**_PLAIN, "episode.batch_invariant": True},
        "the inspection task with Box-Muller normals and the per-robot kernel",
    ),
    EnvIdInfo(
        "leakgym/PipeInspection-v1",
        "inspection",
        "v1",
        "kept for reproducibility",
        RECOMMENDED_ENV_ID,
        _PLAIN,
        "the inspection task, batch-variant, Box-Muller normals, per-robot kernel",
    ),
    EnvIdInfo(
        "leakgym/PipeInspection-v0",
        "paper",
        "v0",
        "kept for reproducibility",
        PAPER_ENV_ID,
        _PLAIN,
        "the paper's task under its old name",
    ),
)

ENV_IDS = tuple(info.env_id for info in ENV_TABLE)
_BY_ID = {info.env_id: info for info in ENV_TABLE}
_WARNED: set[str] = set()


def env_info(env_id: str) -> EnvIdInfo:
    """The :class:`EnvIdInfo` of a registered id.

    Raises
    ------
    ConfigError
        Naming the id and the registered ones.
    """
    try:
        return _BY_ID[env_id]
    except (KeyError, TypeError):
        raise ConfigError(f"env id {env_id!r} is unknown; registered: {', '.join(ENV_IDS)}") from None


def option_sections(options: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Dotted ``section.field`` options as nested config sections."""
    out: dict[str, dict[str, Any]] = {}
    for key, value in options.items():
        section, name = key.split(".", 1)
        out.setdefault(section, {})[name] = value
    return out


def implementation_options(config: Any) -> dict[str, Any]:
    """The implementation options of an ``InspectionConfig`` (or ``SimulatorParams``, which
    has no ``episode`` section), dotted keys."""
    out = {}
    for key in IMPLEMENTATION_OPTIONS:
        section, name = key.split(".", 1)
        if hasattr(config, section):
            out[key] = getattr(getattr(config, section), name)
    return out


def deprecation_message(env_id: str) -> str:
    """What ``gym.make`` of a deprecated id says: the id that replaces it and the options that
    reproduce its bits there."""
    info = env_info(env_id)
    sections = ", ".join(f"{section}={values!r}" for section, values in info.option_kwargs().items())
    return (
        f"{env_id} is deprecated and will be removed in leakgym {REMOVED_IN}; it is kept for reproducibility. "
        f"Use {info.replacement} (to reproduce its bits there: gym.make({info.replacement!r}, {sections}))."
    )


def warn_deprecated(env_id: str, stacklevel: int = 2) -> None:
    """Emit the :class:`DeprecationWarning` of a deprecated id, once per process."""
    if env_id in _WARNED or not env_info(env_id).deprecated:
        return
    _WARNED.add(env_id)
    warnings.warn(deprecation_message(env_id), DeprecationWarning, stacklevel=stacklevel + 1)


def make_deprecated(*, deprecated_id: str, **kwargs: Any):
    """Entry point of a deprecated id: warn (once), then build the env of its settings."""
    from .pipe_inspection import PipeInspectionEnv

    warn_deprecated(deprecated_id, stacklevel=3)  # attributed to the caller of gym.make
    return PipeInspectionEnv(**kwargs)


def make_deprecated_vector(*, deprecated_id: str, num_envs: int, **kwargs: Any):
    """Vector entry point of a deprecated id (as :func:`make_deprecated`)."""
    from .vector import PipeInspectionVectorEnv

    warn_deprecated(deprecated_id, stacklevel=3)
    return PipeInspectionVectorEnv(num_envs, **kwargs)


make_deprecated.metadata = {"render_modes": ["rgb_array"], "render_fps": 50}  # what gym.make checks


def register_envs() -> None:
    """Register every id of :data:`ENV_TABLE` with Gymnasium (idempotent); ``import leakgym`` calls it.

    Each id passes its ``version`` to the env, which starts from that version's settings
    (``configs/env/<version>.yaml`` over the v0 defaults); user keywords override them. A
    deprecated id also passes its own name, for its warning.
    """
    import gymnasium as gym

    for info in ENV_TABLE:
        if info.env_id in gym.registry:
            continue
        if info.deprecated:
            entry = {
                "entry_point": "leakgym.envs.registry:make_deprecated",
                "vector_entry_point": "leakgym.envs.registry:make_deprecated_vector",
                "kwargs": {"version": info.version, "deprecated_id": info.env_id},
            }
        else:
            entry = {
                "entry_point": "leakgym.envs.pipe_inspection:PipeInspectionEnv",
                "vector_entry_point": "leakgym.envs.vector:PipeInspectionVectorEnv",
                "kwargs": {"version": info.version},
            }
        gym.register(id=info.env_id, max_episode_steps=None, **entry)


def table_markdown() -> str:
    """:data:`ENV_TABLE` as a markdown table (the docs' list of ids)."""
    rows = ["| id | task | status | implementation options |", "|---|---|---|---|"]
    for info in ENV_TABLE:
        options = ", ".join(f"`{k}={v!r}`" for k, v in info.options.items())
        status = info.status if not info.deprecated else f"{info.status} (use `{info.replacement}`)"
        rows.append(f"| `{info.env_id}` | {info.task} | {status} | {options} |")
    return "\n".join(rows)


def env_id_for_version(version: str) -> str:
    """The id that starts from the settings ``version``: the recommended one where one does."""
    matches = [info for info in ENV_TABLE if info.version == version]
    if not matches:
        raise ConfigError(f"version={version!r} is unknown; valid: {', '.join(sorted({i.version for i in ENV_TABLE}))}")
    return next((info for info in matches if not info.deprecated), matches[0]).env_id
