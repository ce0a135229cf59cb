"""Train a stable-baselines3 speed policy (PPO or SAC) on PipeInspection-v0 or -v1 through the SB3 adapter.

Configuration
-------------
YAML in the rl-zoo3 style: one block keyed by the environment id (``leakgym/PipeInspection-v0``
or ``-v1``: the env is built with that version's settings), holding ``algo``,
``n_envs``, ``n_timesteps``, ``policy``, ``policy_kwargs``, ``normalize``, ``env_kwargs``
(``detector`` plus any ``PipeInspection-v0`` config section) and the algorithm's
hyperparameters at the same level, as rl-zoo3 writes them::

    leakgym/PipeInspection-v0:
      algo: ppo
      n_envs: 16
      n_timesteps: 2000000
      policy: MlpPolicy
      policy_kwargs: {net_arch: [64, 64], activation_fn: tanh}
      normalize: {norm_obs: true, norm_reward: true}
      env_kwargs: {detector: matched_filter}
      learning_rate: 3.0e-4
      ...

With ``residual: true`` (PPO) the policy's action is a correction added to the heuristic's
command (:mod:`.residual`). ``n_timesteps`` and the frequencies count decisions (a v1
decision is ``episode.decision_period_s`` = 0.06 s, three 20 ms control steps).

Command-line overrides (``--set n_timesteps=200000``, ``--set env_kwargs.detector=x.pt``)
are YAML values at dotted paths. Unknown keys, wrong types and bad values raise
:class:`~leakgym.validation.ConfigError` naming the field.

Run directory (rl-zoo3 layout)
------------------------------
::

    RUN/leakgym-PipeInspection-v0.zip        final model
    RUN/best_model.zip                       best mean evaluation return so far
    RUN/evaluations.npz                      EvalCallback's timesteps, results, ep_lengths
    RUN/rl_model_<N>_steps.zip               periodic checkpoints (+ rl_model_vecnormalize_<N>_steps.pkl)
    RUN/leakgym-PipeInspection-v0/config.yml the resolved config (loadable with --config)
    RUN/leakgym-PipeInspection-v0/args.yml   the command and its arguments
    RUN/leakgym-PipeInspection-v0/vecnormalize.pkl
    RUN/progress.csv                         SB3's training log
    RUN/run.json                             status, timesteps, wall time, env-steps/s, version

Every zip is written atomically and carries leakgym's metadata and its own normalisation
statistics (:mod:`.checkpoint`); the ``.pkl`` files are for rl-zoo3 tools only and are
never read back. Frequencies (``eval_freq``, ``save_freq``) are in env-steps, summed over
the ``n_envs`` sub-environments (SB3's callbacks count calls, so they are divided by
``n_envs``).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import os
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import yaml

import leakgym
from leakgym.envs import ENV_IDS
from leakgym.envs.config import build_config, load_yaml
from leakgym.envs.core import SCALAR_FEATURES
from leakgym.detectors.factory import DETECTOR_NAMES
from leakgym.envs.layout import feature_names
from leakgym.io import atomic_open, atomic_write_json, locks_output
from leakgym.overrides import apply_overrides, parse_override, plain_copy  # noqa: F401  (re-exported)
from leakgym.shipped import config_path
from leakgym.validation import ConfigError, from_dict, require_int, require_positive, require_range, to_dict

from .checkpoint import algorithm_class, load_model, normalization_meta, read_meta, restore_normalization, save_model

ENV_ID = ENV_IDS[0]
ENV_NAME = ENV_ID.replace("/", "-")  # rl-zoo3's file-system name of the env id


def env_name(env_id: str) -> str:
    """rl-zoo3's file-system name of an env id."""
    return env_id.replace("/", "-")


def env_version(env_id: str) -> str:
    """``"v1"`` for ``leakgym/PipeInspection-v1``."""
    return env_id.rsplit("-", 1)[1]
ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu")
# Seeds of training and evaluation-during-training sections; held-out evaluation uses seeds
# below TRAIN_SEED_BASE, so a trained policy never saw its test sections.
TRAIN_SEED_BASE = 1_000_000
EVAL_SEED_BASE = 2_000_000


# -- configuration ---------------------------------------------------------------------
@dataclass(frozen=True)
class PPOParams:
    """PPO hyperparameters (SB3's names and meanings; ``n_steps`` per sub-env)."""

    learning_rate: float = 3e-4
    n_steps: int = 512
    batch_size: int = 512
    n_epochs: int = 5
    gamma: float = 0.999
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: float | None = None
    normalize_advantage: bool = True
    use_sde: bool = False
    sde_sample_freq: int = -1

    def __post_init__(self) -> None:
        require_positive("learning_rate", self.learning_rate)
        require_int("n_steps", self.n_steps, minimum=2)
        require_int("batch_size", self.batch_size, minimum=2)
        require_int("n_epochs", self.n_epochs, minimum=1)
        require_range("gamma", self.gamma, 0.0, 1.0)
        require_range("gae_lambda", self.gae_lambda, 0.0, 1.0)
        require_positive("clip_range", self.clip_range)
        require_range("ent_coef", self.ent_coef, 0.0, 1.0)
        require_positive("vf_coef", self.vf_coef)
        require_positive("max_grad_norm", self.max_grad_norm)
        if self.target_kl is not None:
            require_positive("target_kl", self.target_kl)


@dataclass(frozen=True)
class SACParams:
    """SAC hyperparameters (SB3's names; ``ent_coef`` a number or ``"auto"``)."""

    learning_rate: float = 3e-4
    buffer_size: int = 200_000
    learning_starts: int = 10_000
    batch_size: int = 256
    tau: float = 0.005
    gamma: float = 0.999
    train_freq: int = 1
    gradient_steps: int = 1
    ent_coef: str | float = "auto"
    target_update_interval: int = 1
    use_sde: bool = False

    def __post_init__(self) -> None:
        require_positive("learning_rate", self.learning_rate)
        require_int("buffer_size", self.buffer_size, minimum=1)
        require_int("learning_starts", self.learning_starts, minimum=0)
        require_int("batch_size", self.batch_size, minimum=1)
        require_range("tau", self.tau, 0.0, 1.0)
        require_range("gamma", self.gamma, 0.0, 1.0)
        require_int("train_freq", self.train_freq, minimum=1)
        require_int("gradient_steps", self.gradient_steps, minimum=-1)
        require_int("target_update_interval", self.target_update_interval, minimum=1)
        if isinstance(self.ent_coef, str):
            if not (self.ent_coef == "auto" or self.ent_coef.startswith("auto_")):
                raise ConfigError(f"ent_coef must be a number, 'auto' or 'auto_<init>', got {self.ent_coef!r}")
        else:
            require_positive("ent_coef", self.ent_coef)


HYPERPARAMS = {"ppo": PPOParams, "sac": SACParams}


FEATURES = ("all", "scalars")


def _scalar_features_class():
    """SB3 features extractor that keeps the scalar features and drops the force windows."""
    import torch
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

    class ScalarFeatures(BaseFeaturesExtractor):
        """The last ``len(SCALAR_FEATURES)`` entries of the observation: speed, detector
        outputs, pipe map, progress, ... (see ``leakgym.envs.core.SCALAR_FEATURES``)."""

        def __init__(self, observation_space) -> None:
            super().__init__(observation_space, features_dim=len(SCALAR_FEATURES))

        def forward(self, observations: torch.Tensor) -> torch.Tensor:
            return observations[..., -len(SCALAR_FEATURES):]

    return ScalarFeatures


@dataclass(frozen=True)
class PolicyKwargs:
    """``policy_kwargs``: hidden layer sizes (shared by actor and critic), activation name,
    initial log-std of the Gaussian actions (None: the algorithm's default), (PPO only)
    orthogonal initialisation, and which observation entries the networks read:
    ``features: all`` (force windows and scalars) or ``scalars`` (the detector's outputs,
    the pipe map and the robot state only; the detector in the loop already condenses the
    force windows)."""

    net_arch: tuple[int, ...] = (64, 64)
    activation_fn: str = "tanh"
    log_std_init: float | None = None
    ortho_init: bool = True
    features: str = "all"

    def __post_init__(self) -> None:
        for i, width in enumerate(self.net_arch):
            require_int(f"policy_kwargs.net_arch[{i}]", width, minimum=1)
        if self.activation_fn not in ACTIVATIONS:
            raise ConfigError(f"policy_kwargs.activation_fn must be one of {ACTIVATIONS}, got {self.activation_fn!r}")
        if self.features not in FEATURES:
            raise ConfigError(f"policy_kwargs.features must be one of {FEATURES}, got {self.features!r}")

    def for_sb3(self, algo: str) -> dict[str, Any]:
        import torch.nn as nn

        activation = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU}
        out: dict[str, Any] = dict(net_arch=list(self.net_arch), activation_fn=activation[self.activation_fn])
        if self.log_std_init is not None:
            out["log_std_init"] = self.log_std_init
        if algo == "ppo":
            out["ortho_init"] = self.ortho_init
        if self.features == "scalars":
            out["features_extractor_class"] = _scalar_features_class()
        return out


@dataclass(frozen=True)
class NormalizeParams:
    """``normalize``: SB3 ``VecNormalize`` settings (``enabled: false`` or ``normalize: false``
    to train on raw observations and rewards)."""

    enabled: bool = True
    norm_obs: bool = True
    norm_reward: bool = True
    clip_obs: float = 10.0
    clip_reward: float = 10.0

    def __post_init__(self) -> None:
        require_positive("normalize.clip_obs", self.clip_obs)
        require_positive("normalize.clip_reward", self.clip_reward)


@dataclass(frozen=True)
class TrainConfig:
    """A resolved training configuration (see the module docstring).

    Parameters
    ----------
    algo : {"ppo", "sac"}
    n_envs : int
        Sub-environments of the SB3 adapter (robots stepped together).
    n_timesteps : int
        Total env-steps (summed over sub-envs).
    policy : str
        SB3 policy name.
    policy_kwargs : PolicyKwargs
    normalize : NormalizeParams
    env_kwargs : dict
        ``detector`` and ``PipeInspection-v0`` config sections (validated by ``build_config``).
    eval_freq, save_freq : int
        Evaluation and checkpoint periods in env-steps (0 disables).
    n_eval_episodes : int
        Episodes per evaluation (run batched, the same sections every time).
    initial_command : float
        Initial mean speed command of the policy (the bias of its action head; SB3 starts at
        0, a robot that does not move and so never sees a leak or the end of the pipe).
    residual : bool
        PPO only: the action is a correction added to the hand-written heuristic's command
        (:mod:`.residual`), and the action head starts at zero, so training starts at the
        heuristic (``initial_command`` is then unused).
    pretrain_episodes, pretrain_epochs : int
        PPO only: before reinforcement learning, clone the hand-written heuristic from this
        many demonstration episodes (0: no pretraining) for this many epochs, and fit the
        critic to the demonstrations' returns (see :func:`pretrain_from_heuristic`).
    seed : int
    device : str
    torch_threads : int
    hyperparams : PPOParams or SACParams
    """

    algo: str = "ppo"
    n_envs: int = 16
    n_timesteps: int = 1_000_000
    policy: str = "MlpPolicy"
    policy_kwargs: PolicyKwargs = field(default_factory=PolicyKwargs)
    normalize: NormalizeParams = field(default_factory=NormalizeParams)
    env_kwargs: dict = field(default_factory=dict)
    eval_freq: int = 100_000
    n_eval_episodes: int = 16
    save_freq: int = 200_000
    initial_command: float = 0.0
    residual: bool = False
    pretrain_episodes: int = 0
    pretrain_epochs: int = 30
    seed: int = 0
    device: str = "cpu"
    torch_threads: int = 1
    hyperparams: PPOParams | SACParams = field(default_factory=PPOParams)
    env_id: str = ENV_ID

    @property
    def env_name(self) -> str:
        return env_name(self.env_id)

    def to_block(self) -> dict[str, Any]:
        """The rl-zoo3-style block (flat hyperparameters) that reproduces this config (the env
        id is its key, not in it)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "env_id":
                continue
            if f.name == "hyperparams":
                out.update(to_dict(value))
            else:
                out[f.name] = to_dict(value) if dataclasses.is_dataclass(value) else value
        return _plain(out)


COMMON_KEYS = tuple(f.name for f in dataclasses.fields(TrainConfig) if f.name not in ("hyperparams", "env_id"))
ENV_KWARGS_KEYS = ("config", "detector")


def _plain(value: Any) -> Any:
    """YAML/JSON-friendly copy: tuples to lists, numpy scalars to Python."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _env_block(data: Mapping[str, Any], source: str) -> tuple[str, dict[str, Any]]:
    """The env id and its block in an rl-zoo3-style mapping (exactly one of ``ENV_IDS``)."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source} must be a mapping keyed by an env id, one of {list(ENV_IDS)}")
    unknown = sorted(set(data) - set(ENV_IDS))
    if unknown:
        raise ConfigError(f"{source}: unknown env id(s) {', '.join(map(repr, unknown))}; the config must be "
                          f"keyed by one of {list(ENV_IDS)}")
    ids = [k for k in ENV_IDS if k in data]
    if len(ids) != 1:
        raise ConfigError(f"{source} must hold exactly one block, keyed by one of {list(ENV_IDS)}; got "
                          f"{ids or 'none'}")
    env_id = ids[0]
    block = data[env_id]
    if block is None:
        return env_id, {}
    if not isinstance(block, Mapping):
        raise ConfigError(f"{source}: {env_id} must be a mapping of hyperparameters, got {block!r}")
    return env_id, plain_copy(dict(block))


def check_env_kwargs(env_kwargs: Any, env_id: str = ENV_ID):
    """Validate ``env_kwargs`` (detector aside) and return the environment's ``InspectionConfig``."""
    if not isinstance(env_kwargs, Mapping):
        raise ConfigError(f"env_kwargs must be a mapping, got {env_kwargs!r}")
    kwargs = dict(env_kwargs)
    detector = kwargs.pop("detector", None)
    if detector is not None and not isinstance(detector, (str, Mapping)):
        raise ConfigError(f"env_kwargs.detector must be one of {DETECTOR_NAMES}, a .pt checkpoint path or a "
                          f"mapping, got {detector!r}")
    if isinstance(detector, str) and detector not in DETECTOR_NAMES and not detector.endswith(".pt"):
        raise ConfigError(f"env_kwargs.detector={detector!r} is neither one of {DETECTOR_NAMES} nor a .pt "
                          "checkpoint")
    config = kwargs.pop("config", None)
    try:
        return build_config(config, version=env_version(env_id), **kwargs)
    except ConfigError as exc:
        raise ConfigError(f"env_kwargs: {exc}") from None


def build_train_config(block: Mapping[str, Any], env_id: str = ENV_ID) -> TrainConfig:
    """Strictly build a :class:`TrainConfig` from a flat rl-zoo3-style block for ``env_id``."""
    block = dict(block)
    algo = block.get("algo", "ppo")
    if algo not in HYPERPARAMS:
        raise ConfigError(f"algo must be one of {', '.join(HYPERPARAMS)}, got {algo!r}")
    hyper_cls = HYPERPARAMS[algo]
    hyper_keys = {f.name for f in dataclasses.fields(hyper_cls)}
    unknown = sorted(set(block) - set(COMMON_KEYS) - hyper_keys)
    if unknown:
        raise ConfigError(f"unknown key(s) {', '.join(unknown)} for algo={algo}; valid keys: "
                          f"{', '.join(sorted(set(COMMON_KEYS) | hyper_keys))}")
    hyper = from_dict(hyper_cls, {k: block.pop(k) for k in list(block) if k in hyper_keys})
    normalize = block.get("normalize", True)
    if isinstance(normalize, bool):
        block["normalize"] = {"enabled": normalize}
    elif not isinstance(normalize, Mapping):
        raise ConfigError(f"normalize must be true, false or a mapping of VecNormalize settings, got {normalize!r}")
    env_kwargs = block.get("env_kwargs") or {}
    env_config = check_env_kwargs(env_kwargs, env_id)
    block["env_kwargs"] = env_kwargs
    cfg = from_dict(TrainConfig, block)
    cfg = dataclasses.replace(cfg, hyperparams=hyper, env_kwargs=_plain(dict(env_kwargs)), env_id=env_id)
    if cfg.residual and algo != "ppo":
        raise ConfigError(f"residual needs algo=ppo, got algo={algo}")
    if cfg.residual and cfg.pretrain_episodes:
        raise ConfigError("residual and pretrain_episodes exclude each other (a residual policy starts at "
                          "the heuristic already)")
    if cfg.policy_kwargs.features == "scalars" and tuple(feature_names(env_config)) != SCALAR_FEATURES:
        raise ConfigError("policy_kwargs.features=scalars needs the v0 observation layout (mode both, no "
                          "history or pass features); with observation.mode=features the observation is "
                          "scalars already: use features=all")
    require_int("n_envs", cfg.n_envs, minimum=1)
    require_int("n_timesteps", cfg.n_timesteps, minimum=0)  # 0: initialisation (and pretraining) only
    require_int("eval_freq", cfg.eval_freq, minimum=0)
    require_int("save_freq", cfg.save_freq, minimum=0)
    require_int("n_eval_episodes", cfg.n_eval_episodes, minimum=1)
    require_int("seed", cfg.seed, minimum=0)
    require_int("torch_threads", cfg.torch_threads, minimum=1)
    require_range("initial_command", cfg.initial_command, -0.99, 0.99)
    require_int("pretrain_episodes", cfg.pretrain_episodes, minimum=0)
    require_int("pretrain_epochs", cfg.pretrain_epochs, minimum=1)
    if cfg.pretrain_episodes and algo != "ppo":
        raise ConfigError(f"pretrain_episodes needs algo=ppo, got algo={algo}")
    if cfg.policy not in algorithm_class(algo).policy_aliases:
        raise ConfigError(f"policy={cfg.policy!r} is not a policy of {algo}; valid: "
                          f"{', '.join(algorithm_class(algo).policy_aliases)}")
    if cfg.device != "cpu" and not cfg.device.startswith("cuda") and cfg.device != "auto":
        raise ConfigError(f"device must be 'cpu', 'cuda[:i]' or 'auto', got {cfg.device!r}")
    if algo == "ppo":
        rollout = cfg.n_envs * cfg.hyperparams.n_steps
        if cfg.hyperparams.batch_size > rollout:
            raise ConfigError(f"batch_size={cfg.hyperparams.batch_size} exceeds n_envs * n_steps = {rollout}")
    return cfg


def load_train_config(config: str | os.PathLike | Mapping[str, Any] | None = None,
                      overrides: Sequence[str] = ()) -> TrainConfig:
    """Read an rl-zoo3-style YAML file (or mapping), apply ``key=value`` overrides, validate.

    ``config=None`` uses ``configs/policy/ppo.yaml``.
    """
    if config is None:
        config = config_path("policy/ppo.yaml")
    if isinstance(config, (str, os.PathLike)):
        source = os.fspath(config)
        data = load_yaml(config)
    elif isinstance(config, Mapping):
        source, data = "config", dict(config)
    else:
        raise ConfigError(f"config must be a YAML path or a mapping, got {type(config).__name__}")
    env_id, block = _env_block(data, source)
    block = apply_overrides(block, overrides)
    return build_train_config(block, env_id)


# -- environments ----------------------------------------------------------------------
def make_env(cfg: TrainConfig, n_envs: int, seed: int, training: bool, detector: Any = None):
    """The SB3 adapter for ``cfg.env_kwargs``, wrapped in ``VecMonitor`` and (if enabled)
    ``VecNormalize`` (``training=False``: frozen statistics, raw rewards)."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from leakgym.sb3 import PipeInspectionSB3VecEnv

    kwargs = dict(cfg.env_kwargs)
    spec = kwargs.pop("detector", None) if detector is None else detector
    kwargs.pop("detector", None)
    config = build_config(kwargs.pop("config", None), version=env_version(cfg.env_id), **kwargs)
    env = PipeInspectionSB3VecEnv(n_envs, config=config, detector=spec, seed=seed)
    if cfg.residual:
        from .baselines import HeuristicPolicy
        from .residual import ResidualVecEnv

        env = ResidualVecEnv(env, HeuristicPolicy(config))
    env = VecMonitor(env)
    norm = cfg.normalize
    if norm.enabled:
        env = VecNormalize(env, training=training, norm_obs=norm.norm_obs,
                           norm_reward=norm.norm_reward and training, clip_obs=norm.clip_obs,
                           clip_reward=norm.clip_reward, gamma=cfg.hyperparams.gamma)
    return env


def _adapter(env):
    while hasattr(env, "venv"):
        env = env.venv
    return env


def observation_features(config, residual: bool) -> list[str]:
    """Names of the scalar entries of a policy's observation (the residual command last)."""
    from .residual import RESIDUAL_FEATURE

    return list(feature_names(config)) + ([RESIDUAL_FEATURE] if residual else [])


def policy_meta(model, cfg: TrainConfig, env, status: str) -> dict[str, Any]:
    """The ``leakgym_meta`` stored in every zip of a run."""
    adapter = _adapter(env)
    return _plain(dict(
        leakgym_version=leakgym.__version__, env_id=cfg.env_id, algo=cfg.algo, policy=cfg.policy,
        observation_shape=[adapter.observation_space.shape[0] + int(cfg.residual)],
        action_shape=list(adapter.action_space.shape), residual=cfg.residual,
        scalar_features=observation_features(adapter.config, cfg.residual), env_config=to_dict(adapter.config),
        detector=cfg.env_kwargs.get("detector", "matched_filter"), hyperparams=to_dict(cfg.hyperparams),
        train_config=cfg.to_block(), normalization=normalization_meta(model.get_vec_normalize_env()),
        num_timesteps=int(model.num_timesteps), status=status,
    ))


def set_initial_command(model, algo: str, command: float) -> None:
    """Bias the policy's action head so its initial mean command is ``command``."""
    import torch

    with torch.no_grad():
        if algo == "ppo":
            model.policy.action_net.bias.fill_(command)  # Gaussian mean, clipped to [-1, 1]
        else:
            model.policy.actor.mu.bias.fill_(math.atanh(command))  # SAC squashes with tanh


PRETRAIN_SEED_BASE = 3_000_000
PRETRAIN_NOISE = 0.3  # std of the command noise while collecting demonstrations


def pretrain_from_heuristic(model, cfg: TrainConfig, env, progress: bool = False) -> dict[str, float]:
    r"""Behaviour-clone :class:`~leakgym_agents.speed.baselines.HeuristicPolicy` into a PPO model.

    The heuristic, without re-checks (their mode is internal state that a policy of the
    current observation cannot clone), drives ``cfg.pretrain_episodes`` sections (seeds from
    3e6, disjoint from training and evaluation) with noise added to its commands; the labels
    are its clean commands (noise injection against the clone copying the last command it
    sees in the observation). Their observations set the ``VecNormalize`` statistics; the
    actor's mean is fitted to the heuristic's commands and the critic to the demonstrations'
    discounted returns-to-go (rewards scaled as ``VecNormalize`` will scale them), by
    minimising

    .. math:: \frac{1}{n}\sum_t (\mu_\theta(o_t) - a_t)^2 + (V_\phi(o_t) - G_t)^2,
              \quad G_t = \sum_{k \ge 0} \gamma^k \tilde r_{t+k}.

    Reinforcement learning then starts from an adaptive policy and a critic that already
    values it. Returns the final losses.
    """
    import torch

    from .baselines import HeuristicParams, HeuristicPolicy
    from .rollout import run_episodes

    adapter = _adapter(env)
    episodes = cfg.pretrain_episodes
    gamma = cfg.hyperparams.gamma
    steps: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []

    def record(obs, actions, reward, active, done):
        steps.append((obs.copy(), np.asarray(actions, dtype=np.float64).reshape(-1), reward.copy(), active, done))

    seeds = PRETRAIN_SEED_BASE + 1000 * cfg.seed + np.arange(episodes)
    teacher = HeuristicPolicy(adapter.config, HeuristicParams(rechecks=False))
    noise_rng = np.random.default_rng(cfg.seed)

    class NoisyTeacher:
        """The teacher's commands plus white noise: the observation holds the last command,
        and without the noise a clone learns to repeat it instead of reading the pipe map."""

        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            action, _ = teacher.predict(observation)
            noise = PRETRAIN_NOISE * noise_rng.standard_normal(action.shape)
            return np.clip(action + noise, -1.0, 1.0).astype(np.float32), None

    def record(obs, actions, reward, active, done):
        label, _ = teacher.predict(obs)  # memoryless teacher: the clean command for obs
        steps.append((obs.copy(), label[:, 0].astype(np.float64), reward.copy(), active, done))

    run_episodes(adapter.config, adapter.detector, NoisyTeacher(), seeds, on_step=record,
                 progress=progress, desc="heuristic demonstrations")
    obs = np.stack([s[0] for s in steps])  # (T, E, D)
    act = np.stack([s[1] for s in steps])
    rew = np.stack([s[2] for s in steps])
    active = np.stack([s[3] for s in steps])
    # Returns-to-go per episode (rewards after an episode's end are zero: it is inactive).
    returns = np.zeros_like(rew)
    running = np.zeros(episodes)
    for t in range(rew.shape[0] - 1, -1, -1):
        running = rew[t] + gamma * running * active[t]
        returns[t] = running
    # The reward scale VecNormalize uses: the std of the running discounted return.
    forward = np.zeros(episodes)
    discounted = []
    for t in range(rew.shape[0]):
        forward = forward * gamma + rew[t]
        discounted.append(forward[active[t]].copy())
    discounted = np.concatenate(discounted)
    o, a, g = obs[active], act[active], returns[active]
    vec_normalize = model.get_vec_normalize_env()
    if vec_normalize is not None:
        if vec_normalize.norm_obs:
            vec_normalize.obs_rms.mean = o.mean(axis=0).astype(np.float64)
            vec_normalize.obs_rms.var = o.var(axis=0).astype(np.float64)
            vec_normalize.obs_rms.count = float(o.shape[0])
        vec_normalize.ret_rms.mean = np.float64(discounted.mean())
        vec_normalize.ret_rms.var = np.float64(discounted.var())
        vec_normalize.ret_rms.count = float(discounted.size)
        o = vec_normalize.normalize_obs(o.astype(np.float32))
        if vec_normalize.norm_reward:
            g = g / np.sqrt(vec_normalize.ret_rms.var + vec_normalize.epsilon)
    policy = model.policy
    device = policy.device
    o_t = torch.as_tensor(o, dtype=torch.float32, device=device)
    a_t = torch.as_tensor(a, dtype=torch.float32, device=device)[:, None]
    g_t = torch.as_tensor(g, dtype=torch.float32, device=device)[:, None]
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-3)
    generator = torch.Generator().manual_seed(cfg.seed)
    n = o_t.shape[0]
    batch = min(1024, n)
    losses = {"actor": float("nan"), "critic": float("nan")}
    for _ in range(cfg.pretrain_epochs):
        order = torch.randperm(n, generator=generator)
        for start in range(0, n, batch):
            idx = order[start:start + batch]
            features = policy.extract_features(o_t[idx])
            if isinstance(features, tuple):  # separate actor and critic feature extractors
                latent_pi, latent_vf = policy.mlp_extractor.forward_actor(features[0]), \
                    policy.mlp_extractor.forward_critic(features[1])
            else:
                latent_pi, latent_vf = policy.mlp_extractor(features)
            actor = torch.mean((policy.action_net(latent_pi) - a_t[idx]) ** 2)
            critic = torch.mean((policy.value_net(latent_vf) - g_t[idx]) ** 2)
            optimizer.zero_grad()
            (actor + critic).backward()
            optimizer.step()
            losses = {"actor": actor.item(), "critic": critic.item()}
    return losses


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
                os.replace(Path(self.log_path).with_suffix(".npz"), run_dir / "evaluations.npz")
                if self.best_mean_reward > best:
                    save_model(self.model, run_dir / "best_model.zip",
                               policy_meta(self.model, cfg, self.training_env, "best"))
                    _write_run_json(run_dir, best_mean_reward=float(self.best_mean_reward),
                                    best_timesteps=int(self.num_timesteps))
            return result

    callbacks = []
    if cfg.save_freq:
        callbacks.append(AtomicCheckpointCallback(max(cfg.save_freq // cfg.n_envs, 1), os.fspath(run_dir)))
    if cfg.eval_freq:
        staging = run_dir / ".evaluations"
        evaluate = SeededEvalCallback(eval_env, n_eval_episodes=cfg.n_eval_episodes,
                                      eval_freq=max(cfg.eval_freq // cfg.n_envs, 1), log_path=os.fspath(staging),
                                      best_model_save_path=None, deterministic=True, verbose=1)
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
    path = save_model(model, run_dir / f"rl_model_{steps}_steps.zip",
                      policy_meta(model, cfg, model.get_env(), status))
    _save_vecnormalize_pkl(model, run_dir / f"rl_model_vecnormalize_{steps}_steps.pkl")
    return path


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
    data.update(_plain(fields))
    atomic_write_json(run_dir / "run.json", data)


def _write_config_files(run_dir: Path, cfg: TrainConfig, argv: Sequence[str] | None) -> None:
    params = run_dir / cfg.env_name
    params.mkdir(parents=True, exist_ok=True)
    with atomic_open(params / "config.yml", "w") as handle:
        yaml.safe_dump({cfg.env_id: cfg.to_block()}, handle, sort_keys=False)
    command = "python train.py policy " + " ".join(shlex.quote(a) for a in argv) if argv is not None else None
    with atomic_open(params / "args.yml", "w") as handle:
        yaml.safe_dump(_plain(dict(command=command, argv=list(argv) if argv is not None else None,
                                   python=sys.executable, leakgym_version=leakgym.__version__)),
                       handle, sort_keys=False)


# -- training ----------------------------------------------------------------------------
@locks_output("out_dir", command="policy")
def train_policy(config: str | os.PathLike | Mapping[str, Any] | None, out_dir: str | os.PathLike,
                 overrides: Sequence[str] = (), seed: int | None = None, progress: bool = True,
                 resume: str | os.PathLike | None = None, argv: Sequence[str] | None = None) -> Path:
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
        Continue from this checkpoint zip up to ``n_timesteps`` in total.
    argv : sequence of str, optional
        The command line, recorded in ``args.yml``.

    Returns
    -------
    Path
        ``out_dir/leakgym-PipeInspection-v0.zip``. On Ctrl-C the current model is saved as a
        checkpoint and as this file, ``run.json`` says ``interrupted``, and
        :class:`KeyboardInterrupt` is raised again for the caller.
    """
    import torch
    from stable_baselines3.common.logger import configure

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
    eval_env = make_env(cfg, cfg.n_eval_episodes, EVAL_SEED_BASE + 1000 * cfg.seed, training=False,
                        detector=_adapter(env).detector) if cfg.eval_freq else None
    tensorboard = importlib.util.find_spec("tensorboard") is not None
    if resume is not None:
        model, _ = load_model(resume, env.observation_space, env=env, device=cfg.device)
        if cfg.normalize.enabled and resume_meta.get("normalization"):
            restore_normalization(model.get_vec_normalize_env(), resume_meta["normalization"])
        model.set_random_seed(cfg.seed + start_steps)
    else:
        model = algo_cls(cfg.policy, env, seed=cfg.seed, device=cfg.device,
                         policy_kwargs=cfg.policy_kwargs.for_sb3(cfg.algo), verbose=0,
                         **dataclasses.asdict(cfg.hyperparams))
        if cfg.residual:
            from .residual import zero_action_head

            zero_action_head(model)
        else:
            set_initial_command(model, cfg.algo, cfg.initial_command)
        if cfg.pretrain_episodes:
            pretrain_from_heuristic(model, cfg, env, progress=progress)
    log_dir = run_dir if resume is None else run_dir / f"resumed_{start_steps}_steps"
    model.set_logger(configure(os.fspath(log_dir), ["csv"] + (["tensorboard"] if tensorboard else [])))
    _write_config_files(run_dir, cfg, argv)
    previous = _read_run_json(run_dir)
    best = float(previous.get("best_mean_reward", -math.inf)) if resume is not None else -math.inf
    callbacks = _callbacks(cfg, run_dir, eval_env, best)
    _write_run_json(run_dir, status="running", leakgym_version=leakgym.__version__, algo=cfg.algo,
                    n_timesteps=cfg.n_timesteps, resumed_from=os.fspath(resume) if resume else None,
                    tensorboard=tensorboard)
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
    wall = time.perf_counter() - started
    status = "interrupted" if interrupted else "completed"
    if interrupted:
        checkpoint = _save_checkpoint(model, cfg, run_dir, status)
    save_model(model, final, policy_meta(model, cfg, env, status))
    if cfg.normalize.enabled:
        _save_vecnormalize_pkl(model, run_dir / cfg.env_name / "vecnormalize.pkl")
    done = int(model.num_timesteps) - start_steps
    _write_run_json(run_dir, status=status, num_timesteps=int(model.num_timesteps), wall_time_s=wall,
                    env_steps_per_s=done / wall if wall > 0 else None,
                    last_checkpoint=os.fspath(checkpoint) if interrupted else None)
    staging = run_dir / ".evaluations"
    if staging.is_dir() and not any(staging.iterdir()):
        staging.rmdir()
    env.close()
    if interrupted:
        raise KeyboardInterrupt(os.fspath(checkpoint))
    return final
