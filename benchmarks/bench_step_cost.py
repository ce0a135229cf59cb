"""Benchmark: a native vector-env step's cost as ``T(N) = F + N r``, and what it caps native / single at.

Run ``python benchmarks/bench_step_cost.py [--version v4]``. It times one single env
(``gym.make``) and the native vector env at each ``--sizes`` N, all with the matched filter
and random commands in [0.2, 1], and fits ``T(N) = F + N r`` by least squares over ranges of
N. The ratio native / single at N is ``N T(1) / T(N)``; however small ``F`` gets, it stays
below ``T(1) / r``, the single env's step over the per-robot cost, which is printed per fit.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _native_step(version: str, n: int, steps: int, rounds: int) -> float:
    from leakgym.envs.vector import PipeInspectionVectorEnv

    env = PipeInspectionVectorEnv(n, version=version)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = [rng.uniform(0.2, 1.0, size=(n, 1)).astype(np.float32) for _ in range(steps)]
    for a in actions[:10]:
        env.step(a)
    best = np.inf
    for _ in range(rounds):
        start = time.perf_counter()
        for a in actions:
            env.step(a)
        best = min(best, (time.perf_counter() - start) / steps)
    env.close()
    return best


def _single_step(version: str, steps: int, rounds: int) -> float:
    import gymnasium as gym

    import leakgym  # noqa: F401  (registers the environments)

    env = gym.make(f"leakgym/PipeInspection-{version}")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = [rng.uniform(0.2, 1.0, size=(1,)).astype(np.float32) for _ in range(steps)]
    best = np.inf
    for _ in range(rounds):
        start = time.perf_counter()
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        best = min(best, (time.perf_counter() - start) / steps)
    env.close()
    return best


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--version", default="v4")
    parser.add_argument("--sizes", type=int, nargs="+", default=[16, 32, 64, 128, 256, 512, 1024])
    parser.add_argument("--steps", type=int, default=150, help="timed steps per round")
    parser.add_argument("--rounds", type=int, default=3, help="rounds per size (the best is kept)")
    parser.add_argument("--quick", action="store_true", help="a smoke run: two sizes, 20 steps, one round")
    args = parser.parse_args(argv)
    if args.quick:
        args.sizes, args.steps, args.rounds = [16, 64], 20, 1
    print(f"# {args.version}, matched filter, random commands; load average {_load()}")
    single = _single_step(args.version, 2 * args.steps, args.rounds)
    print(f"single env (gym.make): {single * 1e6:.1f} us per step")
    print("| N | ms per step | us per robot | env-steps/s | native / single |")
    print("|---:|---:|---:|---:|---:|")
    rows = []
    for n in args.sizes:
        t = _native_step(args.version, n, args.steps, args.rounds)
        rows.append((n, t))
        print(f"| {n} | {t * 1e3:.3f} | {t / n * 1e6:.2f} | {n / t:,.0f} | {n * single / t:.1f}x |", flush=True)
    sizes, times = (np.array(c, dtype=float) for c in zip(*rows))
    print("| fit over N | F, ms | r, us per robot | ceiling T(1) / r |")
    print("|---|---:|---:|---:|")
    for lo, hi in ((16, 256), (64, 256), (256, 1024)):
        keep = (sizes >= lo) & (sizes <= hi)
        if keep.sum() >= 2:
            r, f = np.polyfit(sizes[keep], times[keep], 1)
            print(f"| {lo}-{hi} | {f * 1e3:.3f} | {r * 1e6:.2f} | {single / r:.1f}x |")
    print(f"load average {_load()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
