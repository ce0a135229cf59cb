"""Benchmark of speed-policy training and the Pareto-dominance target, measured in this run.

``python benchmarks/bench_policy.py throughput``
    PPO env-steps/s on the batched SB3 adapter against the same PPO on a ``DummyVecEnv``
    of single ``PipeInspection-v0`` envs (same config, same detector object, same
    hyperparameters), side by side, plus the raw stepping rate of both without learning.
``python benchmarks/bench_policy.py pareto [--run DIR] [--config PATH]``
    Trains the default PPO config (``configs/policy/ppo.yaml``) and times it, or takes an
    existing run with ``--run``; then evaluates it with every baseline on 100 held-out
    sections (seeds 1000-1099) and prints the table and the dominance verdict against the
    constant-speed front: (a) recall no lower than the best-return constant speed's at
    >= 1.2x its effective speed, or (b) recall above the front at the same effective speed
    with non-overlapping 95 % intervals.
``python benchmarks/bench_policy.py scaling [--n-envs-list 16 32 64 128]``
    The default (v1, residual) PPO config's training rate through the real training stack
    (``make_env``: adapter, residual wrapper, VecMonitor, VecNormalize) for several
    ``n_envs``, and v0's one-decision-per-control-step for reference: decisions/s and
    simulated 20 ms control steps/s (the budget that matters: simulated inspection time).
``python benchmarks/bench_policy.py all``
    throughput and pareto.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def throughput(timesteps: int, n_envs: int) -> dict[str, float]:
    """env-steps/s of PPO on the adapter and on DummyVecEnv, and of bare stepping."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    import leakgym  # noqa: F401  (registers the env)
    from leakgym_agents.speed.config import load_train_config
    from leakgym_agents.speed.pretraining import set_initial_command
    from leakgym.detectors.factory import make_detector
    from leakgym.envs.config import build_config
    from leakgym.sb3 import PipeInspectionSB3VecEnv

    torch.set_num_threads(1)
    cfg = load_train_config(ROOT / "configs" / "policy" / "ppo.yaml", [f"n_envs={n_envs}"])
    config = build_config(None)
    detector = make_detector("matched_filter", config.simulator)
    hyper = {
        k: getattr(cfg.hyperparams, k)
        for k in ("learning_rate", "n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "clip_range")
    }
    envs = {
        "SB3 adapter (batched core)": lambda: PipeInspectionSB3VecEnv(n_envs, config=config, detector=detector, seed=0),
        "DummyVecEnv of single envs": lambda: DummyVecEnv(
            [
                (lambda i=i: gym.make("leakgym/PipeInspection-v0", config=config, detector=detector))
                for i in range(n_envs)
            ]
        ),
    }
    out: dict[str, float] = {}
    for name, factory in envs.items():
        env = factory()
        env.seed(0)
        env.reset()
        actions = np.full((n_envs, 1), 0.6, dtype=np.float32)
        steps = max(timesteps // (4 * n_envs), 50)
        start = time.perf_counter()
        for _ in range(steps):
            env.step(actions)
        out[f"{name}: stepping only"] = steps * n_envs / (time.perf_counter() - start)
        model = PPO("MlpPolicy", env, seed=0, verbose=0, policy_kwargs=cfg.policy_kwargs.for_sb3("ppo"), **hyper)
        set_initial_command(model, "ppo", cfg.initial_command)
        model.learn(cfg.hyperparams.n_steps * n_envs)  # warm-up: one rollout and update
        start = time.perf_counter()
        model.learn(timesteps, reset_num_timesteps=False)
        out[f"{name}: PPO training"] = timesteps / (time.perf_counter() - start)
        env.close()
    return out


def scaling(timesteps: int, n_envs_list, config: str | None) -> list[dict]:
    """Training rate of the default config at several ``n_envs`` (see the module docstring)."""
    import dataclasses
    import os

    import torch
    from stable_baselines3 import PPO

    from leakgym_agents.speed.residual import zero_action_head
    from leakgym_agents.speed.config import load_train_config
    from leakgym_agents.speed.envs import make_env

    torch.set_num_threads(1)
    rows = []
    cases = [(n, []) for n in n_envs_list] + [(16, ["env_kwargs.episode.decision_period_s=0.02"])]
    for n_envs, extra in cases:
        cfg = load_train_config(config or ROOT / "configs" / "policy" / "ppo.yaml", [f"n_envs={n_envs}", *extra])
        env = make_env(cfg, n_envs, 0, training=True)
        model = PPO(
            cfg.policy,
            env,
            seed=0,
            verbose=0,
            policy_kwargs=cfg.policy_kwargs.for_sb3("ppo"),
            **dataclasses.asdict(cfg.hyperparams),
        )
        zero_action_head(model)
        model.learn(cfg.hyperparams.n_steps * n_envs)  # warm-up: one rollout and update
        start = time.perf_counter()
        model.learn(timesteps, reset_num_timesteps=False)
        wall = time.perf_counter() - start
        k = env.get_attr("config")[0].decision_steps
        rows.append(
            dict(
                n_envs=n_envs,
                decision_steps=k,
                decisions_per_s=timesteps / wall,
                control_steps_per_s=timesteps * k / wall,
                load=os.getloadavg()[0],
            )
        )
        print(json.dumps(rows[-1]), flush=True)
        env.close()
    return rows


def pareto(run: str | None, config: str | None, episodes: int, seed: int) -> dict:
    from leakgym_agents.speed.tables import dominance_lines, format_table
    from leakgym_agents.speed.evaluation import evaluate_policies
    from leakgym_agents.speed.training import train_policy

    if run is None:
        out = ROOT / "runs" / "bench_policy" / "ppo_default"
        start = time.perf_counter()
        train_policy(config or ROOT / "configs" / "policy" / "ppo.yaml", out, progress=True)
        train_s = time.perf_counter() - start
        run_dir = out
    else:
        run_dir = Path(run)
        train_s = json.loads((run_dir / "run.json").read_text()).get("wall_time_s")
    start = time.perf_counter()
    report = evaluate_policies(run_dir, episodes, seed, run_dir / f"eval_{seed}_{episodes}", progress=True)
    eval_s = time.perf_counter() - start
    print(f"\ntraining wall time: {train_s:.0f} s" if train_s else "\ntraining wall time: unknown")
    print(f"evaluation of {len(report['policies'])} policies x {episodes} sections: {eval_s:.0f} s\n")
    print(format_table(report["policies"]))
    print()
    for line in dominance_lines(report):
        print(line)
    return report


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("what", choices=("throughput", "scaling", "pareto", "all"))
    parser.add_argument("--n-envs-list", type=int, nargs="+", default=[16, 32, 64, 128])
    parser.add_argument("--timesteps", type=int, default=65536, help="PPO env-steps timed per env kind")
    parser.add_argument("--n-envs", type=int, default=16)
    parser.add_argument("--run", default=None, help="evaluate this run directory instead of training")
    parser.add_argument("--config", default=None, help="training config (default configs/policy/ppo.yaml)")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=20000)
    args = parser.parse_args(argv)
    if args.what in ("throughput", "all"):
        rates = throughput(args.timesteps, args.n_envs)
        width = max(map(len, rates))
        print(f"\nthroughput, {args.n_envs} envs, default env and matched filter (env-steps/s)")
        for name, rate in rates.items():
            print(f"  {name.ljust(width)}  {rate:10.0f}")
        ratio = rates["SB3 adapter (batched core): PPO training"] / rates["DummyVecEnv of single envs: PPO training"]
        print(f"  PPO training speed-up of the adapter over DummyVecEnv: {ratio:.2f}x")
    if args.what == "scaling":
        scaling(args.timesteps, args.n_envs_list, args.config)
    if args.what in ("pareto", "all"):
        pareto(args.run, args.config, args.episodes, args.seed)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
