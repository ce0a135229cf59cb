"""Benchmark: are the detectors robust to the speeds a speed policy drives?

Runs whole inspection episodes (``agents.speed.rollout.run_episodes``) with a constant speed
and with the heuristic policy, each as it is and under four perturbations of its command, for
the matched filter and for LeakNet checkpoints, and prints recall and false alarms per km,
with the verdict of the learned-detector issue's target: under each perturbation recall falls
by at most 0.05 and false alarms per km rise by at most 1.5x against the same policy and
detector unperturbed.

Perturbations (normalised commands, ``v = command x v_max``; phases random per robot):

* ``jitter``: ``+ N(0, 0.1)`` redrawn every 5 control steps (0.1 s), exploration noise;
* ``accelerate``: ``+0.3`` and ``-0.3`` alternately, 1 s each: each swing of 0.78 m/s runs
  the drive at its acceleration limit (``a_max tau`` = 0.3 m/s with the defaults) for 0.3 s;
* ``stop``: command 0 for 0.3 s every 2 s;
* ``reversal``: the command negated for 0.3 s every 3 s (back up, then pass again).

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_detector_speed_robustness.py \\
        --checkpoint runs/default/best.pt --matched-filter --sections 100

Figures depend only on the seeds, not on the machine (the rollout is deterministic); the
wall time and load are printed. The column ``FA`` is the count of false alarms behind the
rate: a ratio of a few counts is dominated by Poisson noise, so use enough sections.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

PERTURBATIONS = ("none", "jitter", "accelerate", "stop", "reversal")


class Perturbed:
    """A policy whose commands are perturbed (see the module docstring); SB3's ``predict``."""

    def __init__(self, base, kind: str, seed: int = 0, control_period_s: float = 0.02) -> None:
        if kind not in PERTURBATIONS:
            raise ValueError(f"perturbation {kind!r} is unknown; valid: {PERTURBATIONS}")
        self.base, self.kind = base, kind
        self.rng = np.random.default_rng(seed)
        self.steps_per_s = int(round(1.0 / control_period_s))
        self.count = None

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        action, _ = self.base.predict(obs, episode_start=episode_start, deterministic=deterministic)
        action = np.asarray(action, dtype=np.float64).reshape(-1, 1)
        n = action.shape[0]
        if self.count is None:
            self.count = self.rng.integers(0, 10 * self.steps_per_s, n)  # random phases
            self.jitter = np.zeros((n, 1))
        k, sps = self.count, self.steps_per_s
        if self.kind == "jitter":
            due = k % 5 == 0
            self.jitter[due] = self.rng.normal(0.0, 0.1, (int(due.sum()), 1))
            action = action + self.jitter
        elif self.kind == "accelerate":
            action = action + np.where((k // sps) % 2 == 0, 0.3, -0.3)[:, None]
        elif self.kind == "stop":
            action = np.where((k % (2 * sps) < int(0.3 * sps))[:, None], 0.0, action)
        elif self.kind == "reversal":
            action = np.where((k % (3 * sps) < int(0.3 * sps))[:, None], -action, action)
        self.count = k + 1
        return np.clip(action, -1.0, 1.0).astype(np.float32), None


def measure(config, detector, policy_name: str, kind: str, seeds) -> dict:
    from leakgym_agents.speed.baselines import ConstantSpeedPolicy, HeuristicPolicy
    from leakgym_agents.speed.rollout import run_episodes

    vmax = config.simulator.robot.max_speed
    base = HeuristicPolicy(config) if policy_name == "heuristic" else ConstantSpeedPolicy(0.5, vmax)
    policy = base if kind == "none" else Perturbed(base, kind, seed=int(seeds[0]),
                                                   control_period_s=config.simulator.timing.control_period_s)
    results, _ = run_episodes(config, detector, policy, seeds)
    km = results.distance.sum() / 1000.0
    return {"recall": float(results.leaks_found.sum() / max(results.leaks_total.sum(), 1)),
            "false_alarms": int(results.false_alarms.sum()), "km": float(km),
            "false_alarms_per_km": float(results.false_alarms.sum() / max(km, 1e-9)),
            "speed": float(results.distance.sum() / results.mission_time.sum())}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", action="append", default=[], help="LeakNet best.pt (repeatable)")
    parser.add_argument("--matched-filter", action="store_true", help="also the matched filter")
    parser.add_argument("--sections", type=int, default=100, help="episodes (seeds from --seed)")
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--policies", default="constant,heuristic")
    parser.add_argument("--perturbations", default=",".join(PERTURBATIONS))
    parser.add_argument("--env-version", default="v0")
    parser.add_argument("--json", default=None, help="also write the figures here")
    args = parser.parse_args(argv)
    import torch

    from leakgym.detectors.factory import make_detector
    from leakgym.envs.config import build_config

    torch.set_num_threads(1)
    config = build_config(version=args.env_version)
    seeds = np.arange(args.seed, args.seed + args.sections)
    detectors = {}
    if args.matched_filter:
        detectors["matched filter"] = None
    for path in args.checkpoint:
        detectors[os.path.basename(os.path.dirname(os.path.abspath(path))) or path] = path
    kinds = [k for k in args.perturbations.split(",") if k]
    if "none" not in kinds:
        kinds.insert(0, "none")
    started = time.perf_counter()
    out: dict = {"load_average": os.getloadavg(), "sections": args.sections, "seed": args.seed,
                 "env_version": args.env_version, "results": {}}
    print(f"{args.sections} sections from seed {args.seed}, {args.env_version}; load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"{'detector':18s} {'policy':10s} {'perturbation':11s} {'recall':>7s} {'FA/km':>8s} {'FA':>5s} {'speed':>6s}"
          f" {'d recall':>9s} {'FA ratio':>8s}  verdict")
    all_met = True
    for det_name, spec in detectors.items():
        detector = make_detector(spec, config.simulator)
        for policy in [p for p in args.policies.split(",") if p]:
            ref = None
            for kind in kinds:
                m = measure(config, detector, policy, kind, seeds)
                out["results"].setdefault(det_name, {}).setdefault(policy, {})[kind] = m
                if kind == "none":
                    ref, tail = m, ""
                else:
                    drop = ref["recall"] - m["recall"]
                    ratio = m["false_alarms_per_km"] / max(ref["false_alarms_per_km"], 1e-9)
                    # No false alarms either way is no rise; with none unperturbed, one per
                    # section's km or less is within the noise of a 1.5x ratio.
                    if ref["false_alarms"] == 0:
                        ratio = 1.0 if m["false_alarms"] == 0 else float("inf")
                    ok = drop <= 0.05 and ratio <= 1.5
                    all_met &= ok
                    m.update(recall_drop=drop, false_alarm_ratio=ratio, met=ok)
                    tail = f" {drop:+9.3f} {ratio:8.2f}  {'met' if ok else 'NOT met'}"
                print(f"{det_name:18s} {policy:10s} {kind:11s} {m['recall']:7.3f} {m['false_alarms_per_km']:8.1f} "
                      f"{m['false_alarms']:5d} {m['speed']:6.3f}{tail}", flush=True)
    out["wall_s"] = time.perf_counter() - started
    out["load_average_end"] = os.getloadavg()
    print(f"wall {out['wall_s']:.0f} s; load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(out, handle, indent=1)
    return 0 if all_met else 1


if __name__ == "__main__":
    raise SystemExit(main())
