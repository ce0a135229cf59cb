"""A small, documented hyperparameter search of the default PPO speed policy (PipeInspection-v1).

Each variant is ``configs/policy/ppo.yaml`` with ``--set`` overrides, trained once (seed 0)
and evaluated, with the heuristic and the oracle, on tuning sections (seeds 6000.., disjoint
from training seeds >= 1e6 and from the held-out evaluation seeds 20000.. of the benchmark
protocol, docs/benchmarks.md).
Rows: return, recall, effective speed, false alarms, training wall time.

Run one variant per command (heavy: it trains a policy):
    python benchmarks/search_policy.py --name lr3e-4 \\
        --set learning_rate=3e-4 --out /tmp/search.jsonl
The variants behind the choices on the docs' Speed policies page (docs/speed_policies.md):
default; learning_rate=3e-4; gamma=0.995; n_envs=64; log_std_init=-1.5; and behaviour cloning
then PPO (residual=false, pretrain_episodes=64, with n_timesteps=0 for the cloning stage alone).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--name", required=True)
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--config", default="configs/policy/ppo.yaml")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=6000)
    parser.add_argument("--baselines", action="store_true", help="also evaluate the heuristic and the oracle")
    parser.add_argument("--keep", default=None, help="keep the run directory here")
    parser.add_argument("--out", default=None, help="append the row (JSON line) to this file")
    args = parser.parse_args()

    import torch
    from gymnasium import spaces

    from leakgym.detectors.factory import make_detector
    from leakgym.envs.config import build_config
    from leakgym.envs.core import InspectionCore
    from leakgym_agents.speed.baselines import HeuristicPolicy, OraclePolicy
    from leakgym_agents.speed.checkpoint import ObservationNormalizer, load_model
    from leakgym_agents.speed.trained_policy import SB3Policy
    from leakgym_agents.speed.residual import ResidualPolicy, augmented_space
    from leakgym_agents.speed.rollout import run_episodes
    from leakgym_agents.speed.training import train_policy

    torch.set_num_threads(1)
    overrides = ["eval_freq=0", "save_freq=0", *args.overrides]
    with tempfile.TemporaryDirectory() as tmp:
        run = args.keep or tmp
        started = time.perf_counter()
        path = train_policy(args.config, run, overrides=overrides, progress=False)
        wall = time.perf_counter() - started
        from leakgym_agents.speed.checkpoint import read_meta

        meta = read_meta(path)
        config = build_config(meta["env_config"])
        detector = make_detector(meta["detector"], config.simulator)
        low, high = InspectionCore(1, config, detector).observation_bounds()
        space = spaces.Box(low, high, dtype=np.float32)
        residual = bool(meta.get("residual"))
        model, meta = load_model(path, augmented_space(space) if residual else space)
        norm = ObservationNormalizer(meta["normalization"])
        policy = (
            ResidualPolicy(model, norm, HeuristicPolicy(config), args.name)
            if residual
            else SB3Policy(model, norm, args.name)
        )
        policies = [policy] + ([HeuristicPolicy(config), OraclePolicy(config)] if args.baselines else [])
        seeds = np.arange(args.seed, args.seed + args.episodes)
        row = {
            "name": args.name,
            "overrides": args.overrides,
            "train_wall_s": wall,
            "num_timesteps": meta["num_timesteps"],
            "load": os.getloadavg()[0],
        }
        for p in policies:
            r, _ = run_episodes(config, detector, p, seeds)
            row[p.name] = dict(
                ret=float(r.episode_return.mean()),
                recall=float(r.leaks_found.sum() / max(r.leaks_total.sum(), 1)),
                speed=float(r.distance.sum() / r.mission_time.sum()),
                fa=int(r.false_alarms.sum()),
                reversals=int(r.reversals.sum()),
            )
    print(json.dumps(row), flush=True)
    if args.out:
        with open(args.out, "a", encoding="utf-8") as handle:
            handle.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
