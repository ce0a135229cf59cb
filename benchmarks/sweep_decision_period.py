"""Sweep of PipeInspection-v1's decision period: baselines, residual-PPO throughput and what it learns.

For each decision period (s) it reports, on tuning sections (seeds 6000.., disjoint from
training (>= 1e6) and from the held-out evaluation seeds of the benchmark protocol):

* the heuristic, three constant speeds and the oracle (return, recall, effective speed,
  false alarms), with the matched filter in the loop;
* residual PPO trained with ``configs/policy/ppo.yaml`` for the same number of *control
  steps* (so the same simulated time) at each period, with gamma scaled to the same
  horizon in seconds: training wall time, control steps/s, and the trained policy's figures.

Run (heavy: it trains a policy per period):
    python benchmarks/sweep_decision_period.py \\
        --periods 0.02 0.06 0.1 0.2 --control-steps 1000000 --episodes 100
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import numpy as np


def summary(results) -> dict:
    return {
        "ret": float(results.episode_return.mean()),
        "recall": float(results.leaks_found.sum() / max(results.leaks_total.sum(), 1)),
        "speed": float(results.distance.sum() / results.mission_time.sum()),
        "fa": int(results.false_alarms.sum()),
        "reversals": int(results.reversals.sum()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--periods", type=float, nargs="+", default=[0.02, 0.06, 0.1, 0.2])
    parser.add_argument(
        "--control-steps",
        type=int,
        default=1_000_000,
        help="training budget per period in 20 ms control steps (0: baselines only)",
    )
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=6000)
    parser.add_argument("--config", default="configs/policy/ppo.yaml")
    parser.add_argument("--out", default=None, help="write the rows as JSON here")
    args = parser.parse_args()

    import torch
    from gymnasium import spaces
    from leakgym_agents.speed.baselines import ConstantSpeedPolicy, HeuristicPolicy, OraclePolicy
    from leakgym_agents.speed.checkpoint import ObservationNormalizer, load_model, read_meta
    from leakgym_agents.speed.residual import ResidualPolicy, augmented_space
    from leakgym_agents.speed.rollout import run_episodes
    from leakgym_agents.speed.training import train_policy

    from leakgym.detectors.factory import make_detector
    from leakgym.envs.config import build_config

    torch.set_num_threads(1)
    seeds = np.arange(args.seed, args.seed + args.episodes)
    detector = None
    rows = []
    for period in args.periods:
        cfg = build_config(version="v1", episode={"decision_period_s": period})
        if detector is None:
            detector = make_detector("matched_filter", cfg.simulator)
        row = {"decision_period_s": period, "decision_steps": cfg.decision_steps}
        policies = [
            HeuristicPolicy(cfg),
            ConstantSpeedPolicy(0.5, cfg.robot.max_speed),
            ConstantSpeedPolicy(0.6, cfg.robot.max_speed),
            OraclePolicy(cfg),
        ]
        for policy in policies:
            row[policy.name] = summary(run_episodes(cfg, detector, policy, seeds)[0])
        if args.control_steps:
            decisions = args.control_steps // cfg.decision_steps
            with tempfile.TemporaryDirectory() as tmp:
                started = time.perf_counter()
                path = train_policy(
                    args.config,
                    tmp,
                    progress=False,
                    overrides=[
                        f"n_timesteps={decisions}",
                        "eval_freq=0",
                        "save_freq=0",
                        f"env_kwargs.episode.decision_period_s={period}",
                        # the same discount horizon in seconds (0.99 per 0.1 s decision) at every period
                        f"gamma={0.99 ** (period / 0.1):.6f}",
                    ],
                )
                wall = time.perf_counter() - started
                meta = read_meta(path)
                from leakgym.envs.core import InspectionCore

                low, high = InspectionCore(1, cfg, detector).observation_bounds()
                model, meta = load_model(path, augmented_space(spaces.Box(low, high, dtype=np.float32)))
                policy = ResidualPolicy(
                    model, ObservationNormalizer(meta["normalization"]), HeuristicPolicy(cfg), "residual PPO"
                )
                row["train_wall_s"] = wall
                row["control_steps_per_s"] = args.control_steps / wall
                row["decisions_per_s"] = decisions / wall
                row["residual PPO"] = summary(run_episodes(cfg, detector, policy, seeds)[0])
        rows.append(row)
        print(json.dumps(row), flush=True)
    print(f"load average: {os.getloadavg()}")
    if args.out:
        with open(args.out, "w", encoding="utf-8") as handle:
            json.dump(rows, handle, indent=1)


if __name__ == "__main__":
    main()
