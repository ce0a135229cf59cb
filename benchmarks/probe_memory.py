"""Does the residual speed policy need memory? RecurrentPPO and frame stacking against the MLP.

Issue 8 asks to try a recurrent policy (sb3-contrib ``RecurrentPPO``) or frame stacking if
memory is needed. The v1 feature observation already carries a short history (the detector's
recent scores over position, re-check flags), so this probe measures whether more memory
helps. Every variant is the default residual PPO (``configs/policy/ppo.yaml``: same env,
heuristic, normalisation and hyperparameters, action head zeroed so it starts at the
heuristic) with one change:

- ``mlp``: the default, trained here the same way (the reference);
- ``stack4``: SB3 ``VecFrameStack`` of the last 4 normalised observations;
- ``lstm``: sb3-contrib ``RecurrentPPO`` with ``MlpLstmPolicy`` (one LSTM of 64 units,
  shared between actor and critic; the MLP heads after it keep the default widths).

Each is evaluated on the tuning sections (seeds 6000..6000+E-1, disjoint from training and
from the held-out 20000+ seeds) with the batched rollout that ``train.py evaluate`` uses,
next to the heuristic.

    python benchmarks/probe_memory.py --variants mlp stack4 lstm --episodes 100
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

import numpy as np


def _uptime() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


class ProbePolicy:
    """A trained residual model (optionally stacked or recurrent) behind ``predict``."""

    def __init__(self, model, vecnorm, heuristic, n_stack: int = 1, recurrent: bool = False) -> None:
        self.model, self.vecnorm, self.heuristic = model, vecnorm, heuristic
        self.n_stack, self.recurrent = n_stack, recurrent
        self.name, self._stack, self._state = "probe", None, None

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        obs = np.asarray(observation, dtype=np.float32)
        starts = np.ones(len(obs), bool) if episode_start is None else np.asarray(episode_start, bool)
        command, _ = self.heuristic.predict(obs, episode_start=starts)
        x = self.vecnorm.normalize_obs(np.concatenate([obs, command], axis=1).astype(np.float32))
        if self.n_stack > 1:
            d = x.shape[1]
            if self._stack is None:
                self._stack = np.zeros((len(x), d * self.n_stack), np.float32)
            self._stack[starts] = 0.0  # VecFrameStack zero-fills at an episode start
            self._stack = np.roll(self._stack, -d, axis=1)
            self._stack[:, -d:] = x
            x = self._stack
        if self.recurrent:
            delta, self._state = self.model.predict(x, state=self._state, episode_start=starts, deterministic=True)
        else:
            delta, _ = self.model.predict(x, deterministic=True)
        return np.clip(command + delta, -1.0, 1.0).astype(np.float32), None


def train_variant(variant: str, cfg, steps: int):
    import torch
    from leakgym_agents.speed.residual import zero_action_head
    from leakgym_agents.speed.training import TRAIN_SEED_BASE, make_env
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecFrameStack

    torch.set_num_threads(cfg.torch_threads)
    env = make_env(cfg, cfg.n_envs, TRAIN_SEED_BASE + 1000 * cfg.seed, training=True)
    vecnorm = env
    policy_kwargs = cfg.policy_kwargs.for_sb3("ppo")
    hyper = dataclasses.asdict(cfg.hyperparams)
    if variant == "stack4":
        env = VecFrameStack(env, n_stack=4)
    if variant == "lstm":
        from sb3_contrib import RecurrentPPO

        policy_kwargs.update(lstm_hidden_size=64, n_lstm_layers=1, shared_lstm=True, enable_critic_lstm=False)
        model = RecurrentPPO("MlpLstmPolicy", env, seed=cfg.seed, policy_kwargs=policy_kwargs, verbose=0, **hyper)
    else:
        model = PPO("MlpPolicy", env, seed=cfg.seed, policy_kwargs=policy_kwargs, verbose=0, **hyper)
    zero_action_head(model)
    start = time.perf_counter()
    model.learn(total_timesteps=steps)
    return model, vecnorm, time.perf_counter() - start


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default="configs/policy/ppo.yaml")
    parser.add_argument("--variants", nargs="+", default=["mlp", "stack4", "lstm"], choices=["mlp", "stack4", "lstm"])
    parser.add_argument("--steps", type=int, default=None, help="decisions (default: the config's n_timesteps)")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=6000, help="first evaluation section")
    parser.add_argument("--out", default="benchmarks/results/probe_memory.json")
    args = parser.parse_args(argv)

    from leakgym_agents.speed.baselines import HeuristicPolicy
    from leakgym_agents.speed.evaluation import BOOTSTRAP, summarize
    from leakgym_agents.speed.rollout import run_episodes
    from leakgym_agents.speed.training import _adapter, load_train_config

    from leakgym.detectors.factory import make_detector

    cfg = load_train_config(args.config)
    if not cfg.residual:
        raise SystemExit(f"{args.config}: the probe compares residual policies (residual: true)")
    steps = args.steps or cfg.n_timesteps
    seeds = np.arange(args.seed, args.seed + args.episodes)
    resamples = np.random.default_rng(args.seed).integers(0, args.episodes, size=(BOOTSTRAP, args.episodes))
    report = {
        "config": args.config,
        "decisions": steps,
        "episodes": args.episodes,
        "seeds": [int(seeds[0]), int(seeds[-1])],
        "variants": {},
    }
    config = detector = None
    for variant in args.variants:
        print(f"[{variant}] training {steps} decisions (load {_uptime()})", flush=True)
        model, vecnorm, wall = train_variant(variant, cfg, steps)
        adapter = _adapter(vecnorm)
        config = adapter.config
        detector = detector or make_detector(cfg.env_kwargs.get("detector", "matched_filter"), config.simulator)
        policy = ProbePolicy(
            model,
            vecnorm,
            HeuristicPolicy(config),
            n_stack=4 if variant == "stack4" else 1,
            recurrent=variant == "lstm",
        )
        results, _ = run_episodes(config, detector, policy, seeds)
        summary = summarize(results, resamples)
        summary["training_s"] = wall
        report["variants"][variant] = summary
        print(
            f"[{variant}] {wall:.0f} s, return {summary['return']['mean']:+.2f} "
            f"[{summary['return']['low']:+.2f}, {summary['return']['high']:+.2f}], recall "
            f"{summary['recall']['mean']:.3f}, speed {summary['effective_speed_m_s']['mean']:.3f} m/s "
            f"(load {_uptime()})",
            flush=True,
        )
    heuristic, _ = run_episodes(config, detector, HeuristicPolicy(config), seeds)
    report["heuristic"] = summarize(heuristic, resamples)
    h = report["heuristic"]
    print(
        f"[heuristic] return {h['return']['mean']:+.2f}, recall {h['recall']['mean']:.3f}, "
        f"speed {h['effective_speed_m_s']['mean']:.3f} m/s"
    )
    from leakgym.io.jsonfiles import atomic_write_json

    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(Path(args.out), report)
    print(json.dumps({k: v["return"] for k, v in report["variants"].items()}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
