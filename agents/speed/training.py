"""Train a stable-baselines3 speed policy (PPO or SAC) on a leakgym env id through the SB3 adapter.

The training loop (:func:`train_policy`) over the parts that live beside it: the config
(:mod:`.config`: rl-zoo3-style YAML, ``--set`` overrides, strict validation), the
environments (:mod:`.envs`), the policy's initialisation and behaviour cloning
(:mod:`.pretraining`) and the run directory (:mod:`.run_dir`: callbacks, checkpoints,
``run.json``, rl-zoo3 layout). Their public names stay importable from here.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import os
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import leakgym
from leakgym.io.locks import locks_output
from leakgym.provenance import provenance

from .config import algorithm_class
from .checkpoint import load_model, read_meta, restore_normalization, save_model
from .config import (
    ENV_ID,
    EVAL_SEED_BASE,
    TRAIN_SEED_BASE,
    check_env_kwargs,
    load_train_config,
)
from .envs import _adapter, make_env
from .pretraining import (
    pretrain_from_heuristic,
    set_initial_command,
)
from .run_dir import (
    _callbacks,
    _progress_callback,
    _read_run_json,
    _save_checkpoint,
    _save_vecnormalize_pkl,
    _write_config_files,
    _write_run_json,
    policy_meta,
)
from .replay import load_replay, replay_path
from .run_dir import run_logger, save_replay_beside
from .residual import zero_action_head


def ctrl_c_caused(exc: BaseException) -> bool:
    """Whether ``exc`` comes from a Ctrl-C. One that lands in Python code called from compiled
    numba code (its unpickling of constants) reaches the caller as a ``SystemError`` whose
    cause is the ``KeyboardInterrupt``."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


@locks_output("out_dir", command="policy")
def train_policy(
    config: str | os.PathLike | Mapping[str, Any] | None,
    out_dir: str | os.PathLike,
    overrides: Sequence[str] = (),
    seed: int | None = None,
    progress: bool = True,
    resume: str | os.PathLike | None = None,
    argv: Sequence[str] | None = None,
) -> Path:
    """Train a speed policy and write the run directory; returns the final model's path.

    Parameters
    ----------
    config : path, mapping or None
        rl-zoo3-style YAML or mapping (None: ``configs/policy/ppo.yaml``; with ``resume`` and
        None, the config stored in the checkpoint).
    out_dir : path
        Run directory (created).
    overrides : sequence of str
        ``key.path=value`` overrides.
    seed : int, optional
        Overrides the config's ``seed``.
    progress : bool
        Show SB3's progress bar.
    resume : path, optional
        Continue from this checkpoint zip up to ``n_timesteps`` in total, with its weights,
        optimiser and VecNormalize statistics and (SAC) the replay buffer saved beside it.
        A resumed run is not bit-identical to an uninterrupted one: its environments and
        SB3's generators are re-seeded from the step count it resumes at.
    argv : sequence of str, optional
        The command line, recorded in ``args.yml``.

    Returns
    -------
    Path
        ``out_dir/leakgym-PipeInspection-v4.zip``. On Ctrl-C the current model is saved as a
        checkpoint and as this file, ``run.json`` says ``interrupted``, and
        :class:`KeyboardInterrupt` is raised again for the caller.
    """
    import torch

    overrides = list(overrides)
    if seed is not None:
        overrides.append(f"seed={int(seed)}")
    resume_meta = read_meta(resume) if resume is not None else None
    if config is None and resume_meta is not None:
        config = {resume_meta.get("env_id", ENV_ID): resume_meta["train_config"]}
    cfg = load_train_config(config, overrides)
    run_dir = Path(out_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(cfg.torch_threads)
    algo_cls = algorithm_class(cfg.algo)
    start_steps = int(resume_meta["num_timesteps"]) if resume_meta else 0
    env = make_env(cfg, cfg.n_envs, TRAIN_SEED_BASE + 1000 * cfg.seed + start_steps, training=True)
    eval_env = (
        make_env(
            cfg, cfg.n_eval_episodes, EVAL_SEED_BASE + 1000 * cfg.seed, training=False, detector=_adapter(env).detector
        )
        if cfg.eval_freq
        else None
    )
    tensorboard = importlib.util.find_spec("tensorboard") is not None
    if resume is not None:
        model, _ = load_model(resume, env.observation_space, env=env, device=cfg.device)
        if cfg.normalize.enabled and resume_meta.get("normalization"):
            restore_normalization(model.get_vec_normalize_env(), resume_meta["normalization"])
        model.set_random_seed(cfg.seed + start_steps)
        if getattr(model, "replay_buffer", None) is not None:  # off-policy: keep its transitions
            replay = replay_path(resume)
            if replay.is_file():
                load_replay(model.replay_buffer, replay)
            else:
                print(f"note: no replay buffer {os.fspath(replay)!r} beside the checkpoint: it restarts empty")
    else:
        model = algo_cls(
            cfg.policy,
            env,
            seed=cfg.seed,
            device=cfg.device,
            policy_kwargs=cfg.policy_kwargs.for_sb3(cfg.algo),
            verbose=0,
            **dataclasses.asdict(cfg.hyperparams),
        )
        if cfg.residual:
            zero_action_head(model)
        else:
            set_initial_command(model, cfg.algo, cfg.initial_command)
        if cfg.pretrain_episodes:
            pretrain_from_heuristic(model, cfg, env, progress=progress)
    log_dir = run_dir if resume is None else run_dir / f"resumed_{start_steps}_steps"
    model.set_logger(run_logger(log_dir, tensorboard))
    _write_config_files(run_dir, cfg, argv)
    previous = _read_run_json(run_dir)
    best = float(previous.get("best_mean_reward", -math.inf)) if resume is not None else -math.inf
    callbacks = _callbacks(cfg, run_dir, eval_env, best)
    _write_run_json(
        run_dir,
        status="running",
        leakgym_version=leakgym.__version__,
        provenance=provenance(cfg.env_id, check_env_kwargs(cfg.env_kwargs, cfg.env_id)),
        algo=cfg.algo,
        n_timesteps=cfg.n_timesteps,
        resumed_from=os.fspath(resume) if resume else None,
        tensorboard=tensorboard,
    )
    remaining = cfg.n_timesteps - start_steps
    started = time.perf_counter()
    final = run_dir / f"{cfg.env_name}.zip"
    interrupted = False
    try:
        if remaining > 0:
            if progress:
                callbacks = [callbacks, _progress_callback(remaining)]
            model.learn(total_timesteps=remaining, callback=callbacks, reset_num_timesteps=resume is None)
    except KeyboardInterrupt:
        interrupted = True
    except SystemError as exc:
        if not ctrl_c_caused(exc):
            raise
        interrupted = True
    wall = time.perf_counter() - started
    status = "interrupted" if interrupted else "completed"
    if interrupted:
        checkpoint = _save_checkpoint(model, cfg, run_dir, status)
    save_model(model, final, policy_meta(model, cfg, env, status))
    save_replay_beside(model, final)
    if cfg.normalize.enabled:
        _save_vecnormalize_pkl(model, run_dir / cfg.env_name / "vecnormalize.pkl")
    done = int(model.num_timesteps) - start_steps
    _write_run_json(
        run_dir,
        status=status,
        num_timesteps=int(model.num_timesteps),
        wall_time_s=wall,
        env_steps_per_s=done / wall if wall > 0 else None,
        last_checkpoint=os.fspath(checkpoint) if interrupted else None,
    )
    staging = run_dir / ".evaluations"
    if staging.is_dir() and not any(staging.iterdir()):
        staging.rmdir()
    env.close()
    if interrupted:
        raise KeyboardInterrupt(os.fspath(checkpoint))
    return final
