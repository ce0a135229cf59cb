"""Speed-policy checkpoints: atomic SB3 zips that carry leakgym metadata, loaded without unpickling.

A stable-baselines3 zip holds a JSON ``data`` entry (some values cloudpickled) and torch
state dicts (loaded by SB3 with ``weights_only=True``). leakgym adds one plain-JSON
attribute, ``leakgym_meta``: the leakgym version, the algorithm and policy, the observation
and action shapes with the scalar feature layout, the resolved environment configuration
and detector, the training hyperparameters, and the ``VecNormalize`` statistics. Every zip
is therefore self-contained: evaluation and ``--resume`` need nothing beside it.

Loading reads ``leakgym_meta`` with :mod:`zipfile` and :mod:`json` first and checks the
version and spaces against the environment, so a mismatch is reported before anything is
built. The model is then loaded with every cloudpickled field replaced by an object
rebuilt from the metadata (``custom_objects``), so nothing in the file is unpickled.
"""

from __future__ import annotations

import io
import json
import math
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from leakgym.config.build import from_dict
from leakgym.envs.layout import SCALAR_FEATURES
from leakgym.io.atomic import atomic_open
from leakgym.io.errors import CheckpointError
from leakgym.io.integrity import zip_damage
from leakgym.io.safe_torch import require_safe_torch
from leakgym.io.formats import check_format

from .config import PolicyKwargs, algorithm_class
from .residual import RESIDUAL_FEATURE
from leakgym.envs.layout import feature_names
from leakgym.envs.config import build_config

META_KEY = "leakgym_meta"
# Policy metadata format: 2 adds the provenance block and the detector's SHA-256 (both optional).
FORMAT_NAME = "leakgym.policy"
FORMAT_VERSION = 2
READS = (1, 2)


def normalization_meta(vec_normalize) -> dict[str, Any] | None:
    """JSON-ready statistics of a ``VecNormalize`` wrapper (None without one)."""
    if vec_normalize is None:
        return None
    out: dict[str, Any] = dict(
        norm_obs=bool(vec_normalize.norm_obs),
        norm_reward=bool(vec_normalize.norm_reward),
        clip_obs=float(vec_normalize.clip_obs),
        clip_reward=float(vec_normalize.clip_reward),
        gamma=float(vec_normalize.gamma),
        epsilon=float(vec_normalize.epsilon),
    )
    if vec_normalize.norm_obs:
        rms = vec_normalize.obs_rms
        out.update(obs_mean=rms.mean.tolist(), obs_var=rms.var.tolist(), obs_count=float(rms.count))
    ret = vec_normalize.ret_rms
    out.update(ret_mean=float(ret.mean), ret_var=float(ret.var), ret_count=float(ret.count))
    return out


def restore_normalization(vec_normalize, stats: dict[str, Any]) -> None:
    """Put statistics from :func:`normalization_meta` back into a ``VecNormalize``."""
    if vec_normalize.norm_obs:
        vec_normalize.obs_rms.mean = np.asarray(stats["obs_mean"], dtype=np.float64)
        vec_normalize.obs_rms.var = np.asarray(stats["obs_var"], dtype=np.float64)
        vec_normalize.obs_rms.count = float(stats["obs_count"])
    vec_normalize.ret_rms.mean = np.float64(stats["ret_mean"])
    vec_normalize.ret_rms.var = np.float64(stats["ret_var"])
    vec_normalize.ret_rms.count = float(stats["ret_count"])


class ObservationNormalizer:
    """``VecNormalize``'s observation transform, from stored statistics.

    .. math:: \\tilde o = \\operatorname{clip}\\left(\\frac{o - \\mu}{\\sqrt{\\sigma^2 + \\epsilon}},
              -c, c\\right)

    (identity when the policy was trained without observation normalisation).
    """

    def __init__(self, stats: dict[str, Any] | None) -> None:
        self.enabled = bool(stats and stats.get("norm_obs"))
        if self.enabled:
            self.mean = np.asarray(stats["obs_mean"], dtype=np.float64)
            self.scale = np.sqrt(np.asarray(stats["obs_var"], dtype=np.float64) + float(stats["epsilon"]))
            self.clip = float(stats["clip_obs"])

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if not self.enabled:
            return np.asarray(obs, dtype=np.float32)
        return np.clip((obs - self.mean) / self.scale, -self.clip, self.clip).astype(np.float32)


def save_model(model, path: str | os.PathLike, meta: dict[str, Any]) -> Path:
    """Write ``model`` to ``path`` atomically, with ``meta`` as its ``leakgym_meta``."""
    path = Path(path)
    if path.suffix != ".zip":
        path = path.with_name(path.name + ".zip")
    setattr(model, META_KEY, meta)
    with atomic_open(path, "wb") as handle:
        model.save(handle)
    return path


def read_meta(path: str | os.PathLike) -> dict[str, Any]:
    """``leakgym_meta`` of a policy zip, read as plain JSON (nothing is unpickled).

    Raises
    ------
    CheckpointError
        If the file is missing, not a zip, has no SB3 ``data`` entry or no leakgym metadata.
    """
    return meta_of(read_policy_bytes(path), path)


def read_policy_bytes(path: str | os.PathLike) -> bytes:
    """The bytes of the policy zip at ``path``, read once: every check and the load then use
    these, so a file replaced between the check and the load cannot slip through."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"policy checkpoint {os.fspath(path)!r} does not exist")
    try:
        return path.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"policy checkpoint {os.fspath(path)!r} cannot be read: {exc.strerror or exc}") from None


def meta_of(data: bytes, path: str | os.PathLike) -> dict[str, Any]:
    """``leakgym_meta`` of the policy zip whose bytes are ``data`` (``path`` names it in errors)."""
    damage = zip_damage(io.BytesIO(data))  # SB3 and torch.load do not check the CRCs: a flipped byte would load
    if damage is not None:
        if damage.startswith("not a readable zip"):
            damage = f"not a zip file (corrupt or truncated): {damage}"
        raise CheckpointError(f"policy checkpoint {os.fspath(path)!r} is {damage}")
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            fields = json.loads(archive.read("data"))
    except zipfile.BadZipFile:
        raise CheckpointError(
            f"policy checkpoint {os.fspath(path)!r} is not a zip file (corrupt or truncated)"
        ) from None
    except KeyError:
        raise CheckpointError(
            f"policy checkpoint {os.fspath(path)!r} has no 'data' entry: not a stable-baselines3 model"
        ) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"policy checkpoint {os.fspath(path)!r} has an unreadable 'data' entry: {exc}") from None
    meta = fields.get(META_KEY) if isinstance(fields, dict) else None
    if not isinstance(meta, dict):
        raise CheckpointError(
            f"policy checkpoint {os.fspath(path)!r} carries no leakgym metadata: it was "
            "not written by leakgym's policy training"
        )
    return meta


def check_meta(meta: dict[str, Any], observation_size: int, path: str | os.PathLike = "") -> None:
    """Refuse a checkpoint of a metadata format this leakgym does not read, or for other spaces,
    saying which (metadata from before format versions were stored is format 1)."""
    where = f"policy checkpoint {os.fspath(path)!r}" if path else "policy checkpoint"
    check_format({"format": f"{FORMAT_NAME}/1", **meta}, FORMAT_NAME, FORMAT_VERSION, READS, where)
    shape = tuple(meta.get("observation_shape", ()))
    if shape != (observation_size,):
        raise CheckpointError(
            f"{where} expects observations of shape {shape}, the environment gives "
            f"({observation_size},): the observation window or layout differs"
        )
    if tuple(meta.get("action_shape", ())) != (1,):
        raise CheckpointError(
            f"{where} has action shape {tuple(meta.get('action_shape', ()))}, the environment's is (1,)"
        )
    expected = expected_features(meta)
    if list(meta.get("scalar_features", ())) != expected:
        raise CheckpointError(
            f"{where} was trained on the scalar features {meta.get('scalar_features')}, "
            f"its environment now has {expected}"
        )
    check_normalization(meta.get("normalization"), observation_size, where)


def check_normalization(stats: Any, observation_size: int, where: str = "policy checkpoint") -> None:
    """Refuse VecNormalize statistics that are not what :func:`normalization_meta` writes:
    finite means, non-negative variances and positive counts of the right lengths."""
    if stats is None:
        return
    try:
        if not isinstance(stats, dict):
            raise TypeError("not a mapping")
        for key in ("clip_obs", "clip_reward", "gamma", "epsilon", "ret_mean", "ret_var", "ret_count"):
            value = float(stats[key])
            if not math.isfinite(value) or (key != "ret_mean" and value < 0):
                raise ValueError(f"{key}={value}")
        if not float(stats["epsilon"]) > 0:  # epsilon 0 turns a zero variance into NaN observations
            raise ValueError(f"epsilon={stats['epsilon']} must be > 0")
        if float(stats["ret_count"]) <= 0:
            raise ValueError(f"ret_count={stats['ret_count']}")
        if stats.get("norm_obs"):
            mean = np.asarray(stats["obs_mean"], dtype=np.float64)
            var = np.asarray(stats["obs_var"], dtype=np.float64)
            if mean.shape != (observation_size,) or var.shape != (observation_size,):
                raise ValueError(
                    f"obs_mean/obs_var have shapes {mean.shape}/{var.shape}, the observation ({observation_size},)"
                )
            if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(var)) and np.all(var >= 0)):
                raise ValueError("obs_mean/obs_var hold non-finite or negative values")
            if not float(stats["obs_count"]) > 0:
                raise ValueError(f"obs_count={stats['obs_count']}")
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(
            f"{where}: its VecNormalize statistics are invalid ({type(exc).__name__}: {exc})"
        ) from None


def expected_features(meta: dict[str, Any]) -> list[str]:
    """The scalar features this leakgym gives a policy of the checkpoint's environment."""

    try:
        config = build_config(meta["env_config"])
    except Exception:  # an unbuildable config is reported by the caller that builds the env
        return list(SCALAR_FEATURES) + ([RESIDUAL_FEATURE] if meta.get("residual") else [])
    return list(feature_names(config)) + ([RESIDUAL_FEATURE] if meta.get("residual") else [])


def _custom_objects(meta: dict[str, Any], algo, observation_space, action_space) -> dict[str, Any]:
    """Replacements for every cloudpickled field of the SB3 data, rebuilt from ``meta``."""
    from stable_baselines3.common.buffers import ReplayBuffer, RolloutBuffer

    hyper = meta.get("hyperparams", {})
    policy = meta.get("policy", "MlpPolicy")
    kwargs = meta.get("train_config", {}).get("policy_kwargs", {})
    try:
        policy_kwargs = from_dict(PolicyKwargs, kwargs).for_sb3(meta.get("algo", ""))
    except ValueError as exc:
        raise CheckpointError(f"stored policy_kwargs {kwargs!r} are invalid: {exc}") from None
    if policy not in algo.policy_aliases:
        raise CheckpointError(f"policy={policy!r} is not a policy of {algo.__name__}")
    custom: dict[str, Any] = dict(
        observation_space=observation_space,
        action_space=action_space,
        policy_class=algo.policy_aliases[policy],
        policy_kwargs=policy_kwargs,
        lr_schedule=lambda _: float(hyper.get("learning_rate", 0.0)),
        rollout_buffer_class=RolloutBuffer,
        replay_buffer_class=ReplayBuffer,
        clip_range=float(hyper.get("clip_range", 0.2)),
        train_freq=int(hyper.get("train_freq", 1)),
    )
    return custom


def _pickled_fields(data: bytes) -> list[str]:
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        fields = json.loads(archive.read("data"))
    return [k for k, v in fields.items() if isinstance(v, dict) and ":serialized:" in v]


def load_model(
    path: str | os.PathLike, observation_space: spaces.Box, env=None, device: str = "cpu", data: bytes | None = None
):
    """Load a leakgym policy zip for an environment with ``observation_space``.

    Parameters
    ----------
    path : path-like
        An SB3 zip written by :func:`save_model`.
    observation_space : gymnasium.spaces.Box
        The environment's observation space (checked against the stored shape).
    env : VecEnv, optional
        Attach this environment (to continue training).
    data : bytes, optional
        The file's bytes, if the caller has read them (:func:`read_policy_bytes`); otherwise
        the file is read once here, and the checks and the load use the same bytes.

    Returns
    -------
    model, meta

    Raises
    ------
    CheckpointError
        On a missing or corrupt file, another leakgym version, other spaces, or weights that
        do not fit the stored network.
    """
    path = Path(path)
    require_safe_torch(path, "policy checkpoint")
    if data is None:
        data = read_policy_bytes(path)
    meta = meta_of(data, path)
    check_meta(meta, int(np.prod(observation_space.shape)), path)
    algo = algorithm_class(meta.get("algo", ""))
    action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
    custom = _custom_objects(meta, algo, observation_space, action_space)
    unknown = sorted(set(_pickled_fields(data)) - set(custom))
    # Anything else pickled is episode state (reset on load anyway); never unpickle it.
    custom.update({key: None for key in unknown})
    try:
        model = algo.load(io.BytesIO(data), env=env, device=device, custom_objects=custom)
    except (RuntimeError, KeyError, ValueError, zipfile.BadZipFile, EOFError, OSError) as exc:
        raise CheckpointError(
            f"policy checkpoint {os.fspath(path)!r} could not be loaded: {type(exc).__name__}: {exc}"
        ) from None
    return model, meta
