"""Checkpoint selection on validation sections: per sweep trial, candidates, cached validation returns, the pick.

A trial's run folder holds several checkpoints of one training: the final model,
``best_model.zip`` (the EvalCallback's pick on its own evaluation episodes) and the periodic
``rl_model_<N>_steps.zip``. :func:`select_checkpoint` plays each on the sweep's validation
sections (the first episodes of its ``evaluation`` block: seeds from ``evaluation.seed``,
disjoint from the protocol's sections) with the protocol's env and detector, through
:func:`leakgym.benchmark.protocol.evaluate_agent`, and picks the highest mean return. Only
the chosen checkpoint then plays the protocol's sections, so the choice never sees them.
Every zip carries its own normalisation statistics, so the rl-zoo3 ``.pkl`` files beside the
periodic checkpoints are not read.

Validation returns are cached per trial in ``validation.json`` in the trial folder when it is
writable, else in ``OUT/validation/<trial id>.json``; both are read. An entry is keyed by the
checkpoint's SHA-256 and the validation sections, env id, detector (and its file's SHA-256)
and physics digest, so a rerun plays only what is new (delete the file to recompute).
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from leakgym.benchmark.protocol import BenchmarkProtocol
from leakgym.io.errors import CheckpointError
from leakgym.io.integrity import sha256_file
from leakgym.io.jsonfiles import atomic_write_json, json_safe

CACHE_SCHEMA = "leakgym-validation-cache/1"
CACHE_NAME = "validation.json"
_PERIODIC = re.compile(r"^rl_model_(\d+)_steps\.zip$")


@dataclass(frozen=True)
class Candidate:
    """One checkpoint of a run: ``name`` (``final``, ``best`` or ``steps_<N>``) and its zip."""

    name: str
    path: Path


def candidates(run_dir: str | os.PathLike) -> list[Candidate]:
    """The checkpoints of a run folder: the final model, ``best_model.zip`` and the periodic
    ones by step count, each where present.

    Raises
    ------
    CheckpointError
        The folder holds none of them.
    """
    from .speed.trained_policy import resolve_policy_path

    run = Path(run_dir)
    found = []
    try:
        found.append(Candidate("final", resolve_policy_path(run)))
    except CheckpointError:
        pass  # a run stopped before its final save still has its other checkpoints
    if (run / "best_model.zip").is_file():
        found.append(Candidate("best", run / "best_model.zip"))
    periodic = [(int(m.group(1)), p) for p in run.glob("rl_model_*_steps.zip") if (m := _PERIODIC.match(p.name))]
    found.extend(Candidate(f"steps_{steps}", path) for steps, path in sorted(periodic))
    if not found:
        raise CheckpointError(
            f"run folder {os.fspath(run)!r} has no checkpoint (final model, best_model.zip or rl_model_<N>_steps.zip)"
        )
    return found


def validation_protocol(
    protocol: BenchmarkProtocol, evaluation: dict[str, Any] | None, episodes: int, where: str
) -> BenchmarkProtocol:
    """The validation sections: the first ``episodes`` of the sweep's ``evaluation`` block
    (``{"seed", "episodes"}``), on the protocol's env and detector.

    Raises
    ------
    ValueError
        No evaluation block, ``episodes`` out of range, or sections shared with the protocol's.
    """
    if not isinstance(evaluation, dict) or "seed" not in evaluation or "episodes" not in evaluation:
        raise ValueError(f"{where} names no evaluation sections (evaluation: {{seed, episodes}}): cannot validate")
    available = int(evaluation["episodes"])
    if isinstance(episodes, bool) or not isinstance(episodes, int) or not 1 <= episodes <= available:
        raise ValueError(
            f"--validation-episodes must be an integer in 1..{available} (the sweep evaluated {available} "
            f"sections from seed {evaluation['seed']}), got {episodes!r}"
        )
    validation = BenchmarkProtocol(
        env_id=protocol.env_id, first_seed=int(evaluation["seed"]), sections=episodes, detector=protocol.detector
    )
    shared = np.intersect1d(validation.seeds, protocol.seeds)
    if shared.size:
        raise ValueError(
            f"the validation sections (seeds {validation.first_seed}..{validation.seeds[-1]}) share {shared.size} "
            f"with the protocol's ({protocol.first_seed}..{protocol.seeds[-1]}): selection would see the test"
        )
    return validation


def validation_key(validation: BenchmarkProtocol) -> dict[str, Any]:
    """What a cached validation return depends on besides the checkpoint."""
    from leakgym.provenance import detector_sha256, physics_digest

    return {
        **validation.to_dict(),
        "detector_sha256": detector_sha256(validation.detector),
        "physics": physics_digest(),
    }


class ValidationCache:
    """The cached validation returns of one trial (see the module docstring for where)."""

    def __init__(self, trial_dir: Path, out: Path) -> None:
        self.trial_id = trial_dir.name
        self.fallback = out / "validation" / f"{self.trial_id}.json"
        self.path = trial_dir / CACHE_NAME if _writable(trial_dir) else self.fallback
        self.entries: list[dict[str, Any]] = []
        for path in dict.fromkeys([trial_dir / CACHE_NAME, self.fallback]):
            self.entries.extend(_read_entries(path))

    def get(self, sha256: str, key: dict[str, Any]) -> list[float] | None:
        for entry in self.entries:
            if entry.get("sha256") == sha256 and entry.get("key") == key:
                return [float(r) for r in entry["returns"]]
        return None

    def put(self, checkpoint: Path, sha256: str, key: dict[str, Any], returns: list[float]) -> None:
        """Add an entry and rewrite the cache atomically (falling back to ``OUT`` if the trial
        folder refuses the write)."""
        self.entries.append({"checkpoint": checkpoint.name, "sha256": sha256, "key": key, "returns": returns})
        record = json_safe({"schema": CACHE_SCHEMA, "trial_id": self.trial_id, "entries": self.entries})
        try:
            atomic_write_json(self.path, record)
        except OSError:
            if self.path == self.fallback:
                raise
            self.path = self.fallback
            atomic_write_json(self.path, record)


def _writable(folder: Path) -> bool:
    return os.access(folder, os.W_OK)


def _read_entries(path: Path) -> list[dict[str, Any]]:
    if not path.is_file():
        return []
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return []  # unreadable: recompute and rewrite it
    if not isinstance(data, dict) or data.get("schema") != CACHE_SCHEMA or not isinstance(data.get("entries"), list):
        return []
    return [e for e in data["entries"] if isinstance(e, dict) and isinstance(e.get("returns"), list)]


def select_checkpoint(
    trial_dir: str | os.PathLike,
    run_dir: str | os.PathLike,
    validation: BenchmarkProtocol,
    config,
    detector,
    out: str | os.PathLike,
    *,
    progress: bool = False,
    label: str = "",
    log: Callable[[str], None] = print,
) -> tuple[Path, dict[str, Any]]:
    """Play every candidate checkpoint of a trial on ``validation`` (or read its cached
    return) and pick the highest mean return (the earliest candidate on a tie).

    Parameters
    ----------
    trial_dir, run_dir : path
        The trial's folder (``OUT/trials/<id>``) and its policy run folder.
    validation : BenchmarkProtocol
        The validation sections (:func:`validation_protocol`).
    config, detector
        The env config and detector the policies are built for (the protocol's).
    out : path
        The rows' folder (the cache's fallback home).

    Returns
    -------
    (Path, dict)
        The chosen zip, and the selection record for the row's details: ``chosen``,
        ``validation_return``, ``validation`` (the sections), ``candidates`` (name,
        checkpoint, validation return) and ``cache`` (the file).
    """
    from leakgym.benchmark.protocol import evaluate_agent

    from .speed.trained_policy import trained_policy

    cache = ValidationCache(Path(trial_dir), Path(out))
    key = validation_key(validation)
    found = candidates(run_dir)
    log(
        f"{label}: {len(found)} checkpoints on the validation sections {validation.first_seed}.."
        f"{validation.seeds[-1]} ({', '.join(c.name for c in found)})"
    )
    scored = []
    for cand in found:
        digest = sha256_file(cand.path)
        returns = cache.get(digest, key)
        cached = returns is not None
        if returns is None:
            policy, _ = trained_policy(cand.path, config, detector)
            results = evaluate_agent(policy, validation, progress=progress, desc=f"{label} {cand.name}")
            returns = results.episode_return.tolist()
            cache.put(cand.path, digest, key, returns)
        mean = float(np.mean(returns))
        scored.append((cand, mean))
        log(f"  {cand.name}: validation return {mean:.3f}{' (cached)' if cached else ''}")
    chosen, best = scored[0]
    for cand, mean in scored[1:]:
        if mean > best:
            chosen, best = cand, mean
    log(f"  chosen: {chosen.name} ({best:.3f}); validation returns cached in {os.fspath(cache.path)}")
    record = {
        "rule": "highest mean return on the validation sections",
        "chosen": chosen.name,
        "validation_return": best,
        "validation": validation.to_dict(),
        "candidates": [{"name": c.name, "checkpoint": os.fspath(c.path), "validation_return": m} for c, m in scored],
        "cache": os.fspath(cache.path),
    }
    return chosen.path, record


__all__ = [
    "CACHE_NAME",
    "CACHE_SCHEMA",
    "Candidate",
    "ValidationCache",
    "candidates",
    "select_checkpoint",
    "validation_key",
    "validation_protocol",
]
