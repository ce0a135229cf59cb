"""The speed-policy training config: rl-zoo3-style YAML read strictly into a :class:`TrainConfig`.

Configuration
-------------
YAML in the rl-zoo3 style: one block keyed by the environment id (``leakgym/PipeInspection-v4``,
the recommended id, or another of ``ENV_IDS``: the env is built with that id's settings), holding ``algo``,
``n_envs``, ``n_timesteps``, ``policy``, ``policy_kwargs``, ``normalize``, ``env_kwargs``
(``detector`` plus any ``InspectionConfig`` section) and the algorithm's
hyperparameters at the same level, as rl-zoo3 writes them::

    leakgym/PipeInspection-v4:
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
:class:`~leakgym.config.checks.ConfigError` naming the field.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from leakgym.config.checks import (
    FINITE,
    FRACTION,
    NONNEGATIVE,
    OPTIONAL_POSITIVE,
    POSITIVE,
    Check,
    ConfigError,
    checked,
    each,
    in_range,
    integer,
    one_of,
    optional,
    require_one_of,
    require_positive,
    validate,
)
from leakgym.config.overrides import apply_overrides
from leakgym.config.build import from_dict, to_dict
from leakgym.config.plain import plain_copy, to_plain
from leakgym.config.files import read_mapping
from leakgym.detectors.factory import detector_spec
from leakgym.envs.registry import ENV_IDS, RECOMMENDED_ENV_ID, env_info
from leakgym.envs.config import build_config
from leakgym.envs.layout import SCALAR_FEATURES
from leakgym.envs.layout import feature_names
from leakgym.io.errors import CheckpointError
from leakgym.shipped import config_path


ENV_ID = RECOMMENDED_ENV_ID
ENV_NAME = ENV_ID.replace("/", "-")  # rl-zoo3's file-system name of the env id


def algorithm_class(name: str):
    """The SB3 algorithm class for ``"ppo"``, ``"sac"`` or ``"recurrent_ppo"`` (sb3-contrib's
    ``RecurrentPPO``, an LSTM policy)."""
    from stable_baselines3 import PPO, SAC

    if name == "recurrent_ppo":
        try:
            from sb3_contrib import RecurrentPPO
        except ImportError:
            raise CheckpointError("algo='recurrent_ppo' needs sb3-contrib: pip install 'leakgym[recurrent]'") from None
        return RecurrentPPO
    classes = {"ppo": PPO, "sac": SAC}
    if name not in classes:
        raise CheckpointError(f"algo={name!r} is not supported; valid: {', '.join([*classes, 'recurrent_ppo'])}")
    return classes[name]


def env_name(env_id: str) -> str:
    """rl-zoo3's file-system name of an env id."""
    return env_id.replace("/", "-")


def env_version(env_id: str) -> str:
    """The settings version an env id starts from (``"v4"`` for ``leakgym/PipeInspection-v4``,
    ``"v0"`` for ``leakgym/PaperInspection-v0``)."""
    return env_info(env_id).version


ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu")
# Seeds of training and evaluation-during-training sections; held-out evaluation uses seeds
# below TRAIN_SEED_BASE, so a trained policy never saw its test sections.
TRAIN_SEED_BASE = 1_000_000
EVAL_SEED_BASE = 2_000_000


# -- configuration ---------------------------------------------------------------------
@dataclass(frozen=True)
class PPOParams:
    """PPO hyperparameters (SB3's names and meanings; ``n_steps`` per sub-env), also those of
    ``RecurrentPPO``, which takes the same ones."""

    learning_rate: float = checked(3e-4, POSITIVE)
    n_steps: int = checked(512, integer(minimum=2))
    batch_size: int = checked(512, integer(minimum=2))
    n_epochs: int = checked(5, integer(minimum=1))
    gamma: float = checked(0.999, FRACTION)
    gae_lambda: float = checked(0.95, FRACTION)
    clip_range: float = checked(0.2, POSITIVE)
    ent_coef: float = checked(0.0, FRACTION)
    vf_coef: float = checked(0.5, POSITIVE)
    max_grad_norm: float = checked(0.5, POSITIVE)
    target_kl: float | None = checked(None, OPTIONAL_POSITIVE)
    normalize_advantage: bool = True
    use_sde: bool = False
    sde_sample_freq: int = -1

    def __post_init__(self) -> None:
        validate(self)


def _sac_ent_coef(name: str, value: Any) -> Any:
    """A number > 0, ``"auto"`` or ``"auto_<init>"`` (SB3's learned entropy coefficient)."""
    if isinstance(value, str):
        if not (value == "auto" or value.startswith("auto_")):
            raise ConfigError(f"{name} must be a number, 'auto' or 'auto_<init>', got {value!r}")
        return value
    return require_positive(name, value)


@dataclass(frozen=True)
class SACParams:
    """SAC hyperparameters (SB3's names; ``ent_coef`` a number or ``"auto"``)."""

    learning_rate: float = checked(3e-4, POSITIVE)
    buffer_size: int = checked(200_000, integer(minimum=1))
    learning_starts: int = checked(10_000, integer(minimum=0))
    batch_size: int = checked(256, integer(minimum=1))
    tau: float = checked(0.005, FRACTION)
    gamma: float = checked(0.999, FRACTION)
    train_freq: int = checked(1, integer(minimum=1))
    gradient_steps: int = checked(1, integer(minimum=-1))
    ent_coef: str | float = checked("auto", Check(_sac_ent_coef))
    target_update_interval: int = checked(1, integer(minimum=1))
    use_sde: bool = False

    def __post_init__(self) -> None:
        validate(self)


HYPERPARAMS = {"ppo": PPOParams, "sac": SACParams, "recurrent_ppo": PPOParams}
ON_POLICY = ("ppo", "recurrent_ppo")  # PPO's action head and rollout: residual, initial command
LSTM_KEYS = ("lstm_hidden_size", "n_lstm_layers", "shared_lstm", "enable_critic_lstm")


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
            return observations[..., -len(SCALAR_FEATURES) :]

    return ScalarFeatures


@dataclass(frozen=True)
class PolicyKwargs:
    """``policy_kwargs``: hidden layer sizes (shared by actor and critic), activation name,
    initial log-std of the Gaussian actions (None: the algorithm's default), (PPO only)
    orthogonal initialisation, and which observation entries the networks read:
    ``features: all`` (force windows and scalars) or ``scalars`` (the detector's outputs,
    the pipe map and the robot state only; the detector in the loop already condenses the
    force windows). ``recurrent_ppo`` only: the LSTM's hidden size and layers, whether actor
    and critic share it, and whether the critic has its own (None: sb3-contrib's defaults,
    256 units, 1 layer, not shared, critic LSTM on); the MLP of ``net_arch`` sits on the
    LSTM's output."""

    net_arch: tuple[int, ...] = checked((64, 64), each(integer(minimum=1)))
    activation_fn: str = checked("tanh", one_of(ACTIVATIONS))
    log_std_init: float | None = checked(None, optional(FINITE))
    ortho_init: bool = True
    features: str = checked("all", one_of(FEATURES))
    lstm_hidden_size: int | None = checked(None, optional(integer(minimum=1)))
    n_lstm_layers: int | None = checked(None, optional(integer(minimum=1)))
    shared_lstm: bool | None = None
    enable_critic_lstm: bool | None = None

    def __post_init__(self) -> None:
        validate(self)

    def for_sb3(self, algo: str) -> dict[str, Any]:
        from torch import nn

        activation = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU}
        out: dict[str, Any] = dict(net_arch=list(self.net_arch), activation_fn=activation[self.activation_fn])
        if self.log_std_init is not None:
            out["log_std_init"] = self.log_std_init
        if algo in ON_POLICY:
            out["ortho_init"] = self.ortho_init
        if algo == "recurrent_ppo":
            out.update({k: getattr(self, k) for k in LSTM_KEYS if getattr(self, k) is not None})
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
    clip_obs: float = checked(10.0, POSITIVE)
    clip_reward: float = checked(10.0, POSITIVE)

    def __post_init__(self) -> None:
        validate(self)


def _device(name: str, value: Any) -> str:
    """A torch device SB3 accepts: ``"cpu"``, ``"cuda[:i]"`` or ``"auto"``."""
    if not isinstance(value, str) or not (value in ("cpu", "auto") or value.startswith("cuda")):
        raise ConfigError(f"{name} must be 'cpu', 'cuda[:i]' or 'auto', got {value!r}")
    return value


@dataclass(frozen=True)
class TrainConfig:
    """A resolved training configuration (see the module docstring).

    Parameters
    ----------
    algo : {"ppo", "sac", "recurrent_ppo"}
    n_envs : int
        Sub-environments of the SB3 adapter (robots stepped together).
    n_timesteps : int
        Total env-steps (summed over sub-envs).
    policy : str
        SB3 policy name.
    policy_kwargs : PolicyKwargs
    normalize : NormalizeParams
    env_kwargs : dict
        ``detector`` and ``InspectionConfig`` sections (validated by ``build_config``).
    eval_freq, save_freq : int
        Evaluation and checkpoint periods in env-steps (0 disables).
    n_eval_episodes : int
        Episodes per evaluation (run batched, the same sections every time).
    initial_command : float
        Initial mean speed command of the policy (the bias of its action head; SB3 starts at
        0, a robot that does not move and so never sees a leak or the end of the pipe).
    residual : bool
        PPO and RecurrentPPO only: the action is a correction added to the hand-written heuristic's command
        (:mod:`.residual`), and the action head starts at zero, so training starts at the
        heuristic (``initial_command`` is then unused).
    residual_penalty : float
        With ``residual``: subtract ``residual_penalty * delta^2`` from each training
        decision's reward, where ``delta`` is the correction (0: off). It keeps the policy at
        the heuristic unless deviating pays, which matters where the reward says little
        about speed (a detector with rare alarms); evaluation returns never include it.
    pretrain_episodes, pretrain_epochs : int
        PPO only: before reinforcement learning, clone the hand-written heuristic from this
        many demonstration episodes (0: no pretraining) for this many epochs, and fit the
        critic to the demonstrations' returns (see :func:`pretrain_from_heuristic`).
    seed : int
    device : str
    torch_threads : int
    hyperparams : PPOParams or SACParams
    """

    algo: str = checked("ppo", one_of(tuple(HYPERPARAMS)))
    n_envs: int = checked(16, integer(minimum=1))
    n_timesteps: int = checked(1_000_000, integer(minimum=0))  # 0: initialisation (and pretraining) only
    policy: str = "MlpPolicy"
    policy_kwargs: PolicyKwargs = field(default_factory=PolicyKwargs)
    normalize: NormalizeParams = field(default_factory=NormalizeParams)
    env_kwargs: dict = field(default_factory=dict)
    eval_freq: int = checked(100_000, integer(minimum=0))
    n_eval_episodes: int = checked(16, integer(minimum=1))
    save_freq: int = checked(200_000, integer(minimum=0))
    initial_command: float = checked(0.0, in_range(-0.99, 0.99))
    residual: bool = False
    residual_penalty: float = checked(0.0, NONNEGATIVE)
    pretrain_episodes: int = checked(0, integer(minimum=0))
    pretrain_epochs: int = checked(30, integer(minimum=1))
    seed: int = checked(0, integer(minimum=0))
    device: str = checked("cpu", Check(_device))
    torch_threads: int = checked(1, integer(minimum=1))
    hyperparams: PPOParams | SACParams = field(default_factory=PPOParams)
    env_id: str = checked(ENV_ID, one_of(ENV_IDS))

    def __post_init__(self) -> None:
        validate(self)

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
        return to_plain(out)


COMMON_KEYS = tuple(f.name for f in dataclasses.fields(TrainConfig) if f.name not in ("hyperparams", "env_id"))
ENV_KWARGS_KEYS = ("config", "detector")


def _env_block(data: Mapping[str, Any], source: str) -> tuple[str, dict[str, Any]]:
    """The env id and its block in an rl-zoo3-style mapping (exactly one of ``ENV_IDS``)."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source} must be a mapping keyed by an env id, one of {list(ENV_IDS)}")
    unknown = sorted(set(data) - set(ENV_IDS))
    if unknown:
        raise ConfigError(
            f"{source}: unknown env id(s) {', '.join(map(repr, unknown))}; the config must be "
            f"keyed by one of {list(ENV_IDS)}"
        )
    ids = [k for k in ENV_IDS if k in data]
    if len(ids) != 1:
        raise ConfigError(f"{source} must hold exactly one block, keyed by one of {list(ENV_IDS)}; got {ids or 'none'}")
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
        raise ConfigError(
            f"env_kwargs.detector must be a detector name, a .pt checkpoint path or a mapping, got {detector!r}"
        )
    try:
        detector_spec(detector)  # what make_detector accepts, checked without building it
    except ConfigError as exc:
        raise ConfigError(f"env_kwargs.{exc}") from None
    config = kwargs.pop("config", None)
    try:
        return build_config(config, version=env_version(env_id), **kwargs)
    except ConfigError as exc:
        raise ConfigError(f"env_kwargs: {exc}") from None


def build_train_config(block: Mapping[str, Any], env_id: str = ENV_ID) -> TrainConfig:
    """Strictly build a :class:`TrainConfig` from a flat rl-zoo3-style block for ``env_id``."""
    block = dict(block)
    algo = require_one_of("TrainConfig.algo", block.get("algo", "ppo"), tuple(HYPERPARAMS))
    hyper_cls = HYPERPARAMS[algo]
    hyper_keys = {f.name for f in dataclasses.fields(hyper_cls)}
    unknown = sorted(set(block) - set(COMMON_KEYS) - hyper_keys)
    if unknown:
        raise ConfigError(
            f"unknown key(s) {', '.join(unknown)} for algo={algo}; valid keys: "
            f"{', '.join(sorted(set(COMMON_KEYS) | hyper_keys))}"
        )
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
    cfg = dataclasses.replace(cfg, hyperparams=hyper, env_kwargs=to_plain(dict(env_kwargs)), env_id=env_id)
    if cfg.residual and algo not in ON_POLICY:
        raise ConfigError(f"residual needs algo=ppo or recurrent_ppo, got algo={algo}")
    lstm = [k for k in LSTM_KEYS if getattr(cfg.policy_kwargs, k) is not None]
    if lstm and algo != "recurrent_ppo":
        raise ConfigError(f"policy_kwargs.{lstm[0]} is an LSTM setting: it needs algo=recurrent_ppo, got algo={algo}")
    if cfg.policy_kwargs.shared_lstm and cfg.policy_kwargs.enable_critic_lstm is not False:
        raise ConfigError("policy_kwargs.shared_lstm=true needs enable_critic_lstm: false (one LSTM or two, not both)")
    if cfg.residual_penalty and not cfg.residual:
        raise ConfigError(f"residual_penalty={cfg.residual_penalty} needs residual: true")
    if cfg.residual and cfg.pretrain_episodes:
        raise ConfigError(
            "residual and pretrain_episodes exclude each other (a residual policy starts at the heuristic already)"
        )
    if cfg.policy_kwargs.features == "scalars" and tuple(feature_names(env_config)) != SCALAR_FEATURES:
        raise ConfigError(
            "policy_kwargs.features=scalars needs the v0 observation layout (mode both, no "
            "history or pass features); with observation.mode=features the observation is "
            "scalars already: use features=all"
        )
    if cfg.pretrain_episodes and algo != "ppo":
        raise ConfigError(f"pretrain_episodes needs algo=ppo, got algo={algo}")
    if cfg.policy not in algorithm_class(algo).policy_aliases:
        raise ConfigError(
            f"policy={cfg.policy!r} is not a policy of {algo}; valid: {', '.join(algorithm_class(algo).policy_aliases)}"
        )
    if algo in ON_POLICY:
        rollout = cfg.n_envs * cfg.hyperparams.n_steps
        if cfg.hyperparams.batch_size > rollout:
            raise ConfigError(f"batch_size={cfg.hyperparams.batch_size} exceeds n_envs * n_steps = {rollout}")
    return cfg


def load_train_config(
    config: str | os.PathLike | Mapping[str, Any] | None = None, overrides: Sequence[str] = ()
) -> TrainConfig:
    """Read an rl-zoo3-style YAML file (or mapping), apply ``key=value`` overrides, validate.

    ``config=None`` uses ``configs/policy/ppo.yaml``.
    """
    if config is None:
        config = config_path("policy/ppo.yaml")
    source = os.fspath(config) if isinstance(config, (str, os.PathLike)) else "config"
    env_id, block = _env_block(read_mapping(config, "config"), source)
    block = apply_overrides(block, overrides)
    return build_train_config(block, env_id)
