"""Benchmark: from how many robots should the compiled kernel run threaded?

Steps the native vector env (matched filter, constant command 0.5) with
``kernel.PARALLEL_MIN_BATCH`` at each threshold in turn, alternating so that both see the
same machine load, and prints the env-steps/s (median of ``--repeats``) side by side. The
bits do not depend on the threshold (the kernel advances one robot per iteration), only the
speed does.

    python benchmarks/bench_threshold.py [--sizes 2 8 64 128] [--thresholds 256 4] [--versions v0 v1]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from leakgym.envs.vector import PipeInspectionVectorEnv
from leakgym.physics import kernel


def rate(n: int, version: str, threshold: int, steps: int) -> float:
    """Env-steps/s of ``n`` robots over ``steps`` steps, the kernel threaded from ``threshold``."""
    kernel.PARALLEL_MIN_BATCH = threshold
    env = PipeInspectionVectorEnv(n, version=version)
    env.reset(seed=0)
    action = np.full((n, 1), 0.5, dtype=np.float32)
    for _ in range(20):
        env.step(action)
    start = time.perf_counter()
    for _ in range(steps):
        env.step(action)
    return n * steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[2, 8, 64, 128])
    parser.add_argument("--thresholds", type=int, nargs="+", default=[256, 4])
    parser.add_argument("--versions", nargs="+", default=["v0", "v1"])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="a smoke run: two sizes, 30 steps, one repeat")
    args = parser.parse_args()
    if args.quick:
        args.sizes, args.steps, args.repeats = [2, 64], 30, 1
    default = kernel.PARALLEL_MIN_BATCH
    load = os.getloadavg()
    print(f"# env-steps/s by kernel threading threshold (default {default}; load average {load[0]:.2f})")
    print("| version | N | " + " | ".join(f"threaded from {t}" for t in args.thresholds) + " | ratio last / first |")
    print("|---|---:|" + "---:|" * (len(args.thresholds) + 1))
    for version in args.versions:
        for n in args.sizes:
            runs = {t: [] for t in args.thresholds}
            for _ in range(args.repeats):
                for t in args.thresholds:
                    runs[t].append(rate(n, version, t, args.steps))
            med = [float(np.median(runs[t])) for t in args.thresholds]
            print(f"| {version} | {n} | " + " | ".join(f"{m:,.0f}" for m in med) + f" | {med[-1] / med[0]:.2f} |")
    kernel.PARALLEL_MIN_BATCH = default
    load = os.getloadavg()
    print(f"load average at the end: {load[0]:.2f}")


if __name__ == "__main__":
    main()
