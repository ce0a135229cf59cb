"""The run directory of a speed-policy training: callbacks, checkpoints, ``run.json`` and the config files.

Run directory (rl-zoo3 layout)
------------------------------
::

    RUN/leakgym-PipeInspection-v4.zip        final model
    RUN/best_model.zip                       best mean evaluation return so far
    RUN/evaluations.npz                      EvalCallback's timesteps, results, ep_lengths
    RUN/rl_model_<N>_steps.zip               periodic checkpoints (+ rl_model_vecnormalize_<N>_steps.pkl)
    RUN/*.replay.npz                         SAC: the replay buffer beside each zip (plain arrays)
    RUN/leakgym-PipeInspection-v4/config.yml the resolved config (loadable with --config)
    RUN/leakgym-PipeInspection-v4/args.yml   the command and its arguments
    RUN/leakgym-PipeInspection-v4/vecnormalize.pkl
    RUN/progress.csv                         SB3's training log (rewritten atomically at each dump)
    RUN/run.json                             status, timesteps, wall time, env-steps/s, version

Every zip is written atomically and carries leakgym's metadata and its own normalisation
statistics (:mod:`.checkpoint`); the ``.pkl`` files are for rl-zoo3 tools only and are
never read back. Frequencies (``eval_freq``, ``save_freq``) are in env-steps, summed over
the ``n_envs`` sub-environments (SB3's callbacks count calls, so they are divided by
``n_envs``).
"""

from __future__ import annotations

import io
import math
import os
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

import leakgym
from leakgym.config.build import to_dict
from leakgym.config.plain import to_plain
from leakgym.envs.layout import feature_names
from leakgym.io.atomic import atomic_open, move_into_place
from leakgym.io.jsonfiles import atomic_write_json
from leakgym.io.formats import format_block
from leakgym.provenance import detector_sha256, provenance

from .checkpoint import FORMAT_NAME, FORMAT_VERSION, READS, normalization_meta, save_model
from .config import EVAL_SEED_BASE, TrainConfig
from .envs import _adapter
from .replay import replay_path, save_replay
from .residual import RESIDUAL_FEATURE


def run_logger(log_dir: Path, tensorboard: bool):
    """SB3's logger for a run: ``progress.csv`` (written atomically) and, if asked, TensorBoard."""
    from stable_baselines3.common.logger import CSVOutputFormat, Logger, TensorBoardOutputFormat

    class AtomicCSVOutputFormat(CSVOutputFormat):
        """SB3's CSV log, kept in memory and written atomically after every row, so a kill or
        a power loss leaves the previous complete file, never a torn line."""

        def __init__(self, filename: str | os.PathLike) -> None:  # no super(): it opens the file
            self.path = Path(filename)
            self.file = io.StringIO()
            self.keys: list[str] = []
            self.separator = ","
            self.quotechar = '"'

        def write(self, key_values, key_excluded, step: int = 0) -> None:
            super().write(key_values, key_excluded, step)
            with atomic_open(self.path, "w") as handle:
                handle.write(self.file.getvalue())

    Path(log_dir).mkdir(parents=True, exist_ok=True)
    formats = [AtomicCSVOutputFormat(Path(log_dir) / "progress.csv")]
    if tensorboard:
        formats.append(TensorBoardOutputFormat(os.fspath(log_dir)))
    return Logger(os.fspath(log_dir), formats)


def observation_features(config, residual: bool) -> list[str]:
    """Names of the scalar entries of a policy's observation (the residual command last)."""

    return list(feature_names(config)) + ([RESIDUAL_FEATURE] if residual else [])


def policy_meta(model, cfg: TrainConfig, env, status: str) -> dict[str, Any]:
    """The ``leakgym_meta`` stored in every zip of a run."""
    adapter = _adapter(env)
    return to_plain(
        dict(
            **format_block(FORMAT_NAME, FORMAT_VERSION, READS),
            leakgym_version=leakgym.__version__,
            env_id=cfg.env_id,
            provenance=provenance(cfg.env_id, adapter.config),
            detector_sha256=detector_sha256(cfg.env_kwargs.get("detector", "matched_filter")),
            algo=cfg.algo,
            policy=cfg.policy,
            observation_shape=[adapter.observation_space.shape[0] + int(cfg.residual)],
            action_shape=list(adapter.action_space.shape),
            residual=cfg.residual,
            scalar_features=observation_features(adapter.config, cfg.residual),
            env_config=to_dict(adapter.config),
            detector=cfg.env_kwargs.get("detector", "matched_filter"),
            hyperparams=to_dict(cfg.hyperparams),
            train_config=cfg.to_block(),
            normalization=normalization_meta(model.get_vec_normalize_env()),
            num_timesteps=int(model.num_timesteps),
            status=status,
        )
    )


# -- callbacks -------------------------------------------------------------------------
def _progress_callback(total_steps: int):
    """Env-steps done, as a bar on a terminal or a line every 10 % in a log (SB3's own
    ``progress_bar=True`` needs rich and redraws into log files)."""
    from stable_baselines3.common.callbacks import BaseCallback

    from leakgym.progress import progress_bar

    class ProgressCallback(BaseCallback):
        def _on_training_start(self) -> None:
            self.bar = progress_bar(total_steps, desc="training", unit="step")

        def _on_step(self) -> bool:
            self.bar.update(self.training_env.num_envs)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    return ProgressCallback()


def _callbacks(cfg: TrainConfig, run_dir: Path, eval_env, best_so_far: float):
    from stable_baselines3.common.callbacks import (
        CallbackList,
        CheckpointCallback,
        EvalCallback,
    )

    class AtomicCheckpointCallback(CheckpointCallback):
        """SB3's periodic checkpoint, written atomically with leakgym metadata."""

        def _on_step(self) -> bool:
            if self.n_calls % self.save_freq == 0:
                _save_checkpoint(self.model, cfg, run_dir, "checkpoint")
            return True

    class SeededEvalCallback(EvalCallback):
        """SB3's evaluation on the same sections every time (the eval env is re-seeded), with
        ``evaluations.npz`` and ``best_model.zip`` replaced atomically."""

        def _on_step(self) -> bool:
            due = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
            if due:
                self.eval_env.seed(EVAL_SEED_BASE + 1000 * cfg.seed)
            best = self.best_mean_reward
            result = super()._on_step()
            if due:
                move_into_place(Path(self.log_path).with_suffix(".npz"), run_dir / "evaluations.npz")
                if self.best_mean_reward > best:
                    save_model(
                        self.model, run_dir / "best_model.zip", policy_meta(self.model, cfg, self.training_env, "best")
                    )
                    _write_run_json(
                        run_dir, best_mean_reward=float(self.best_mean_reward), best_timesteps=int(self.num_timesteps)
                    )
            return result

    callbacks = []
    if cfg.save_freq:
        callbacks.append(AtomicCheckpointCallback(max(cfg.save_freq // cfg.n_envs, 1), os.fspath(run_dir)))
    if cfg.eval_freq:
        staging = run_dir / ".evaluations"
        evaluate = SeededEvalCallback(
            eval_env,
            n_eval_episodes=cfg.n_eval_episodes,
            eval_freq=max(cfg.eval_freq // cfg.n_envs, 1),
            log_path=os.fspath(staging),
            best_model_save_path=None,
            deterministic=True,
            verbose=1,
        )
        evaluate.best_mean_reward = best_so_far
        previous = run_dir / "evaluations.npz"
        if previous.is_file() and best_so_far > -math.inf:  # a resumed run keeps its history
            with np.load(previous, allow_pickle=False) as data:
                evaluate.evaluations_timesteps = data["timesteps"].tolist()
                evaluate.evaluations_results = data["results"].tolist()
                evaluate.evaluations_length = data["ep_lengths"].tolist()
        callbacks.append(evaluate)
    return CallbackList(callbacks)


def _save_checkpoint(model, cfg: TrainConfig, run_dir: Path, status: str) -> Path:
    """``rl_model_<N>_steps.zip`` (+ rl-zoo3's ``rl_model_vecnormalize_<N>_steps.pkl``)."""
    steps = int(model.num_timesteps)
    path = save_model(model, run_dir / f"rl_model_{steps}_steps.zip", policy_meta(model, cfg, model.get_env(), status))
    _save_vecnormalize_pkl(model, run_dir / f"rl_model_vecnormalize_{steps}_steps.pkl")
    save_replay_beside(model, path)
    return path


def save_replay_beside(model, checkpoint: Path) -> None:
    """An off-policy model's replay buffer beside ``checkpoint``, so ``--resume`` keeps it."""
    if getattr(model, "replay_buffer", None) is not None:
        save_replay(model.replay_buffer, replay_path(checkpoint))


def _save_vecnormalize_pkl(model, path: Path) -> None:
    vec_normalize = model.get_vec_normalize_env()
    if vec_normalize is None:
        return
    venv, vec_normalize.venv = vec_normalize.venv, None  # SB3 pickles the wrapper; not the envs
    try:
        with atomic_open(path, "wb") as handle:
            import pickle

            pickle.dump(vec_normalize, handle)
    finally:
        vec_normalize.venv = venv


def _read_run_json(run_dir: Path) -> dict[str, Any]:
    import json

    path = run_dir / "run.json"
    if not path.is_file():
        return {}
    with open(path, encoding="utf-8") as handle:
        return json.load(handle)


def _write_run_json(run_dir: Path, **fields: Any) -> None:
    data = _read_run_json(run_dir)
    data.update(to_plain(fields))
    atomic_write_json(run_dir / "run.json", data)


def _write_config_files(run_dir: Path, cfg: TrainConfig, argv: Sequence[str] | None) -> None:
    params = run_dir / cfg.env_name
    params.mkdir(parents=True, exist_ok=True)
    with atomic_open(params / "config.yml", "w") as handle:
        yaml.safe_dump({cfg.env_id: cfg.to_block()}, handle, sort_keys=False)
    command = "python train.py policy " + " ".join(shlex.quote(a) for a in argv) if argv is not None else None
    with atomic_open(params / "args.yml", "w") as handle:
        yaml.safe_dump(
            to_plain(
                dict(
                    command=command,
                    argv=list(argv) if argv is not None else None,
                    python=sys.executable,
                    leakgym_version=leakgym.__version__,
                )
            ),
            handle,
            sort_keys=False,
        )
