"""The benchmark protocol: fixed held-out sections of the recommended env, any agent, one leaderboard row per run.

A :class:`BenchmarkProtocol` names the environment id, the sections (a fixed range of
reset seeds that no training in leakgym uses) and the detector in the loop. Every agent
plays one episode per section, all batched in the env's core (:func:`evaluate_agent`);
the standard metrics (:mod:`leakgym.benchmark.metrics`) of those episodes, with the
per-episode figures, make one leaderboard row (:func:`leaderboard_row`), written with the
command, the commit and the machine (:func:`write_row`).

An agent is one of:

* an object with stable-baselines3's ``predict(obs, state=None, episode_start=None,
  deterministic=True) -> (actions, state)`` (an SB3 model, a recurrent one included: its
  state is passed back each step);
* a batched callable ``obs (N, D) -> actions (N, 1)`` (``batched=True``), as a policy
  trained on a vector env is;
* a callable ``obs (D,) -> action (1,)`` (the default for callables), called once per
  section and step; it must be memoryless, since it is not told where episodes start.

Observations are the env's (float32, unnormalised); actions are the env's normalised
speed commands in [-1, 1]. An agent that learned behind a wrapper (an action offset, an
observation normaliser) applies the same maps inside its callable. An agent with an
``attach(core)`` method is privileged (the oracle): it is handed the env's core and may
read the true leaks; its row says so.

The sections are reset seeds ``first_seed .. first_seed + sections - 1`` with
``first_seed`` = 300 000: below leakgym's training seeds (>= 1 000 000), above the
tuning sections (5000-6099) and the ``evaluate`` command's sections (from 1000 by
default, 20000-20199 in the docs' tables), and distant from the streams a seeded vector
env draws for training. With
``episode.batch_invariant`` (true from v2 on) a section plays the same bits whatever
else runs beside it, so a row does not depend on how the sections are batched.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from ..config.checks import ConfigError, checked, integer, validate
from ..io.jsonfiles import atomic_write_json, json_safe
from ..machine import git_commit, machine_block
from .metrics import EpisodeResults, point_metrics
from .rollout import play_episodes

ROW_SCHEMA = "leakgym-leaderboard-row/1"
RECOMMENDED_ENV_ID = "leakgym/PipeInspection-v4"
FIRST_SEED = 300_000
ROW_KINDS = ("baseline", "trained", "third-party")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")


@dataclass(frozen=True)
class BenchmarkProtocol:
    """What every leaderboard row of one table was measured on.

    Parameters
    ----------
    env_id : str
        A registered Gymnasium id (default: the recommended ``leakgym/PipeInspection-v4``).
    first_seed : int
        Reset seed of the first section.
    sections : int
        Number of sections (episodes), seeds ``first_seed .. first_seed + sections - 1``.
    detector : str
        The detector in the loop, as the env's ``detector`` argument: ``"pretrained"`` (the
        shipped LeakNet, the default), ``"matched_filter"``, or a checkpoint path.
    """

    env_id: str = RECOMMENDED_ENV_ID
    first_seed: int = checked(FIRST_SEED, integer(minimum=0))
    sections: int = checked(200, integer(minimum=1))
    detector: str = "pretrained"

    def __post_init__(self) -> None:
        validate(self)
        for name in ("env_id", "detector"):
            value = getattr(self, name)
            if not isinstance(value, str) or not value:
                raise ConfigError(f"BenchmarkProtocol.{name} must be a non-empty string, got {value!r}")
        import leakgym  # noqa: F401  (registers the ids)

        if self.env_id not in gym.registry:
            raise ConfigError(f"BenchmarkProtocol.env_id={self.env_id!r} is not a registered Gymnasium id")

    @property
    def seeds(self) -> np.ndarray:
        """The sections' reset seeds, in order."""
        return np.arange(self.first_seed, self.first_seed + self.sections, dtype=np.int64)

    def quick(self, sections: int = 8) -> BenchmarkProtocol:
        """The same protocol on its first ``sections`` sections only (for smoke tests and CI;
        its rows form a table of their own)."""
        return dataclasses.replace(self, sections=sections)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Any, where: str = "protocol") -> BenchmarkProtocol:
        """The protocol a row names; unknown or missing keys raise, naming ``where``."""
        if not isinstance(data, dict):
            raise ConfigError(f"{where} must be a mapping, got {data!r}")
        names = {f.name for f in dataclasses.fields(cls)}
        if set(data) != names:
            raise ConfigError(f"{where} must have exactly the keys {sorted(names)}, got {sorted(data)}")
        return cls(**data)

    def make_env(self, num_envs: int | None = None) -> gym.vector.VectorEnv:
        """The protocol's env as a native vector env of ``num_envs`` (default: ``sections``) sub-envs."""
        return gym.make_vec(
            self.env_id,
            num_envs=self.sections if num_envs is None else num_envs,
            vectorization_mode="vector_entry_point",
            detector=self.detector,
        )

    def config(self):
        """The env's :class:`~leakgym.envs.config.InspectionConfig` (what baselines are built for)."""
        env = self.make_env(1)
        try:
            return env.unwrapped.config
        finally:
            env.close()


def agent_actions(agent: Any, batched: bool = False) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """``act(obs (N, D), episode_start (N,)) -> actions (N,)`` for any kind of agent (see the
    module docstring): an object with ``predict``, a batched callable, or a callable of one
    observation."""
    if hasattr(agent, "predict"):
        state = None

        def act(obs, episode_start):
            nonlocal state
            out = agent.predict(obs, state=state, episode_start=episode_start, deterministic=True)
            if not (isinstance(out, tuple) and len(out) == 2):
                raise TypeError(
                    f"agent.predict must return (actions, state) as SB3 models do, got {type(out).__name__}"
                )
            actions, state = out
            return np.asarray(actions, dtype=np.float64)

        return act
    if not callable(agent):
        raise TypeError(f"agent must have a predict method (an SB3 model) or be callable, got {type(agent).__name__}")
    if batched:
        return lambda obs, episode_start: np.asarray(agent(obs), dtype=np.float64)

    def act_each(obs, episode_start):
        actions = np.empty(obs.shape[0])
        for i, o in enumerate(obs):
            a = np.asarray(agent(o), dtype=np.float64)
            if a.size != 1:
                raise ValueError(
                    f"a single-observation agent must return one action, got shape {a.shape} "
                    "(pass batched=True for an agent that takes a batch)"
                )
            actions[i] = a.reshape(())
        return actions

    return act_each


def evaluate_agent(
    agent: Any,
    protocol: BenchmarkProtocol | None = None,
    *,
    batched: bool = False,
    progress: bool = False,
    desc: str = "",
) -> EpisodeResults:
    """Play the protocol's sections with ``agent``, one episode each, batched in one vector env.

    Parameters
    ----------
    agent : object
        See the module docstring.
    protocol : BenchmarkProtocol, optional
        Default: ``BenchmarkProtocol()``.
    batched : bool
        A callable agent takes a batch of observations (else one at a time).
    progress : bool
        Show a progress bar.

    Returns
    -------
    EpisodeResults
    """
    protocol = BenchmarkProtocol() if protocol is None else protocol
    act = agent_actions(agent, batched)
    env = protocol.make_env()
    try:
        core = env.unwrapped.core
        if hasattr(agent, "attach"):
            agent.attach(core)
        return play_episodes(core, act, protocol.seeds, progress=progress, desc=desc)
    finally:
        env.close()


def leaderboard_row(
    agent: str,
    results: EpisodeResults,
    protocol: BenchmarkProtocol,
    *,
    training_seed: int | None = None,
    kind: str = "trained",
    privileged: bool = False,
    description: str = "",
    details: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """One leaderboard row: the agent, its training seed, the protocol, the metrics and the
    per-episode figures they come from (``details``: anything else worth keeping, e.g. the
    checkpoint path)."""
    if not isinstance(agent, str) or not _NAME.match(agent):
        raise ValueError(f"agent name must be letters, digits, '_', '.', '+' or '-', got {agent!r}")
    if kind not in ROW_KINDS:
        raise ValueError(f"kind must be one of {', '.join(ROW_KINDS)}, got {kind!r}")
    if training_seed is not None and (isinstance(training_seed, bool) or not isinstance(training_seed, int)):
        raise ValueError(f"training_seed must be None or an int, got {training_seed!r}")
    if not np.array_equal(results.seeds, protocol.seeds):
        raise ValueError("results were not played on the protocol's sections (seeds differ)")
    return {
        "schema": ROW_SCHEMA,
        "agent": agent,
        "training_seed": training_seed,
        "kind": kind,
        "privileged": bool(privileged),
        "description": description,
        "protocol": protocol.to_dict(),
        "metrics": point_metrics(results),
        "episodes": {
            "seed": results.seeds.tolist(),
            "return": results.episode_return.tolist(),
            "mission_time_s": results.mission_time.tolist(),
            "distance_m": results.distance.tolist(),
            "leaks_total": results.leaks_total.tolist(),
            "leaks_found": results.leaks_found.tolist(),
            "false_alarms": results.false_alarms.tolist(),
            "alarms": results.alarms.tolist(),
            "rechecks": results.rechecks.tolist(),
            "reversals": results.reversals.tolist(),
            "steps": results.steps.tolist(),
            "terminated": results.terminated.tolist(),
            "phi_errors_rad": results.phi_errors.tolist(),
        },
        "details": dict(details or {}),
    }


def row_filename(row: dict[str, Any]) -> str:
    """``<agent>.json`` for an untrained agent, ``<agent>-seed<k>.json`` for a trained one."""
    seed = row.get("training_seed")
    return f"{row['agent']}.json" if seed is None else f"{row['agent']}-seed{seed}.json"


def write_row(row: dict[str, Any], directory: str | os.PathLike, command: str | None = None) -> Path:
    """Write ``row`` atomically to ``directory/<row_filename>``, with the ``command`` that made
    it (default: this process's command line), the git commit and the machine block."""
    import sys

    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    record = {
        **row,
        "command": " ".join(["python", *sys.argv]) if command is None else command,
        "commit": git_commit(),
        "machine": machine_block(),
    }
    path = out / row_filename(row)
    atomic_write_json(path, json_safe(record))
    return path


_EPISODE_KEYS = {
    "seed": "seeds",
    "return": "episode_return",
    "mission_time_s": "mission_time",
    "distance_m": "distance",
    "leaks_total": "leaks_total",
    "leaks_found": "leaks_found",
    "false_alarms": "false_alarms",
    "alarms": "alarms",
    "rechecks": "rechecks",
    "reversals": "reversals",
    "steps": "steps",
    "terminated": "terminated",
}


def read_row(path: str | os.PathLike) -> dict[str, Any]:
    """A leaderboard row file, checked: JSON, schema, keys, protocol, per-episode lengths.

    Raises
    ------
    ValueError
        Naming the file and what is wrong with it (corrupt JSON, another schema, a missing key).
    """
    path = Path(path)
    try:
        row = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"leaderboard row {os.fspath(path)!r} is not valid JSON (corrupt?): {exc}") from None
    if not isinstance(row, dict) or row.get("schema") != ROW_SCHEMA:
        found = row.get("schema") if isinstance(row, dict) else type(row).__name__
        raise ValueError(f"{os.fspath(path)!r} is not a leaderboard row (schema {found!r}, expected {ROW_SCHEMA!r})")
    missing = [k for k in ("agent", "training_seed", "kind", "protocol", "metrics", "episodes") if k not in row]
    if missing:
        raise ValueError(f"leaderboard row {os.fspath(path)!r} lacks {', '.join(missing)}")
    try:
        protocol = BenchmarkProtocol.from_dict(row["protocol"], where=f"{os.fspath(path)}: protocol")
        results = results_from_row(row)
    except (ConfigError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"leaderboard row {os.fspath(path)!r}: {exc}") from None
    if not np.array_equal(results.seeds, protocol.seeds):
        raise ValueError(f"leaderboard row {os.fspath(path)!r}: its episodes are not the protocol's sections")
    row["path"] = os.fspath(path)
    return row


def read_rows(paths: Iterable[str | os.PathLike]) -> list[dict[str, Any]]:
    """Every row of ``paths``; a directory stands for its ``*.json`` files (sorted)."""
    files: list[Path] = []
    for p in paths:
        p = Path(p)
        if p.is_dir():
            files.extend(sorted(p.glob("*.json")))
        elif p.is_file():
            files.append(p)
        else:
            raise FileNotFoundError(f"leaderboard row {os.fspath(p)!r} does not exist")
    return [read_row(f) for f in files]


def results_from_row(row: dict[str, Any]) -> EpisodeResults:
    """The :class:`EpisodeResults` a row was made from (its ``episodes`` block)."""
    episodes = row["episodes"]
    arrays = {field: np.asarray(episodes[key]) for key, field in _EPISODE_KEYS.items()}
    phi = np.asarray([[np.nan if v is None else v for v in r] for r in episodes["phi_errors_rad"]], dtype=np.float64)
    n = arrays["seeds"].size
    if any(a.shape != (n,) for a in arrays.values()) or phi.shape[0] != n:
        raise ValueError("per-episode lists of different lengths")
    return EpisodeResults(**arrays, phi_errors=phi.reshape(n, -1))


__all__ = [
    "FIRST_SEED",
    "RECOMMENDED_ENV_ID",
    "ROW_KINDS",
    "ROW_SCHEMA",
    "BenchmarkProtocol",
    "agent_actions",
    "evaluate_agent",
    "leaderboard_row",
    "read_row",
    "read_rows",
    "results_from_row",
    "row_filename",
    "write_row",
]
