"""rl-zoo3 hyperparameter files made from leakgym's own policy configs.

leakgym's policy YAML is rl-zoo3 *style* (hyperparameters keyed by env id) but carries keys
that only leakgym's trainer knows (``seed``, ``eval_freq``, ``initial_command``, ...), which
rl-zoo3 would pass on to the algorithm and fail on. :func:`zoo_hyperparams` keeps what
rl-zoo3 understands, in its spelling, and :func:`main` writes the shipped files
``configs/rl_zoo3/<name>.yaml``; a test keeps them equal to a fresh export.

    python -m rl_zoo3.train --algo ppo --env leakgym/PipeInspection-v4 --gym-packages leakgym \
        -conf configs/rl_zoo3/ppo.yaml
"""

from __future__ import annotations

import argparse
import dataclasses
import os
from pathlib import Path
from typing import Any

import yaml

from leakgym.io.atomic import atomic_open

from .config import COMMON_KEYS, TrainConfig, load_train_config

ACTIVATION_CLASSES = {"tanh": "nn.Tanh", "relu": "nn.ReLU", "elu": "nn.ELU", "leaky_relu": "nn.LeakyReLU"}
CARRIED = ("algo", "n_envs", "n_timesteps", "policy", "policy_kwargs", "normalize", "env_kwargs")
# What leakgym's trainer does that rl-zoo3 does not (residual policies, warm starts, ...):
# listed in each file's header so that nobody mistakes the two runs for the same.
LEAKGYM_ONLY = tuple(key for key in COMMON_KEYS if key not in CARRIED)


def zoo_hyperparams(cfg: TrainConfig) -> dict[str, Any]:
    """The rl-zoo3 hyperparameter block for ``cfg`` (rl-zoo3 2.x semantics)."""
    kwargs = cfg.policy_kwargs
    parts = [f"net_arch={list(kwargs.net_arch)}", f"activation_fn={ACTIVATION_CLASSES[kwargs.activation_fn]}"]
    if kwargs.log_std_init is not None:
        parts.append(f"log_std_init={kwargs.log_std_init!r}")
    if cfg.algo == "ppo":
        parts.append(f"ortho_init={kwargs.ortho_init!r}")
    block: dict[str, Any] = {
        "n_envs": cfg.n_envs,
        "n_timesteps": int(cfg.n_timesteps),
        "policy": cfg.policy,
        "policy_kwargs": f"dict({', '.join(parts)})",
    }
    norm = cfg.normalize
    if norm.enabled:
        block["normalize"] = {
            "norm_obs": norm.norm_obs,
            "norm_reward": norm.norm_reward,
            "clip_obs": norm.clip_obs,
            "clip_reward": norm.clip_reward,
        }
    if cfg.env_kwargs:
        block["env_kwargs"] = dict(cfg.env_kwargs)
    block.update({k: v for k, v in dataclasses.asdict(cfg.hyperparams).items()})
    return block


def zoo_file_text(config: str | os.PathLike) -> str:
    """The text of the rl-zoo3 file for the leakgym policy config at ``config``."""
    cfg = load_train_config(config)
    if cfg.policy_kwargs.features != "all":
        raise ValueError(
            f"{os.fspath(config)}: policy_kwargs.features={cfg.policy_kwargs.features!r} uses a "
            "leakgym feature extractor that rl-zoo3 cannot build"
        )
    name = Path(config).name
    header = (
        f"# rl-zoo3 hyperparameters made from configs/policy/{name} by\n"
        f"#   python -m leakgym_agents.speed.zoo configs/policy/{name}\n"
        "# (tests/test_rl_zoo3.py keeps it equal to a fresh export). Use:\n"
        f"#   python -m rl_zoo3.train --algo {cfg.algo} --env {cfg.env_id} --gym-packages leakgym "
        f"-conf configs/rl_zoo3/{name}\n"
        "# Not carried over (leakgym's trainer only): " + ", ".join(LEAKGYM_ONLY) + ".\n"
    )
    return header + yaml.safe_dump({cfg.env_id: zoo_hyperparams(cfg)}, sort_keys=False)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m leakgym_agents.speed.zoo",
        description="Write the rl-zoo3 hyperparameter file for a leakgym policy config.",
    )
    parser.add_argument("configs", nargs="+", help="leakgym policy YAML files (configs/policy/*.yaml)")
    parser.add_argument("--out-dir", default="configs/rl_zoo3", help="where to write (default: configs/rl_zoo3)")
    args = parser.parse_args(argv)
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for config in args.configs:
        target = out_dir / Path(config).name
        with atomic_open(target, "w") as handle:
            handle.write(zoo_file_text(config))
        print(f"wrote {target}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
