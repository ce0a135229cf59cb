"""cProfile of native vector-env steps: where the Python side of one step goes (NumPy calls).

Run ``python benchmarks/profile_vector_step.py --n 1024 --version v1`` (prints the top
functions by own time and the number of calls per step). Development aid, not a benchmark
table: cProfile's overhead inflates Python-heavy functions.
"""

from __future__ import annotations

import argparse
import cProfile
import math
import os
import pstats
import time

import numpy as np

from leakgym.envs import PipeInspectionVectorEnv


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1024)
    parser.add_argument("--version", default="v1")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--top", type=int, default=30)
    parser.add_argument("--rounds", type=int, default=3, help="unprofiled timing rounds (the best is printed)")
    parser.add_argument("--no-profile", action="store_true", help="only the unprofiled timing")
    args = parser.parse_args()
    env = PipeInspectionVectorEnv(args.n, version=args.version)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = [rng.uniform(0.2, 1.0, size=(args.n, 1)).astype(np.float32) for _ in range(args.steps)]
    for a in actions[:10]:
        env.step(a)
    plain = math.inf
    for _ in range(args.rounds):
        start = time.perf_counter()
        for a in actions:
            env.step(a)
        plain = min(plain, (time.perf_counter() - start) / args.steps)
    load = os.getloadavg()
    print(
        f"# {args.version}, N={args.n}: {plain * 1e3:.2f} ms per step unprofiled, best of {args.rounds} "
        f"({args.n / plain:,.0f} env-steps/s); load average {load[0]:.2f}"
    )
    if args.no_profile:
        return
    profile = cProfile.Profile()
    profile.enable()
    for a in actions:
        env.step(a)
    profile.disable()
    stats = pstats.Stats(profile)
    total_calls = sum(v[1] for v in stats.stats.values())
    print(f"# {total_calls / args.steps:.0f} function calls per step")
    stats.sort_stats("tottime").print_stats(args.top)


if __name__ == "__main__":
    main()
