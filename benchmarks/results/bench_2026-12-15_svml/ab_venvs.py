"""Side-by-side env-step rates of one checkout under two Python environments, alternating runs.

For the SVML question: the same working tree, one environment without and one with
``intel-cmplr-lib-rt``. Each run is a fresh subprocess of that environment's interpreter with
its own ``NUMBA_CACHE_DIR`` (numba's cache key does not hold the vector library) and no
thread variables (a plain user script): the timed loop of ``benchmarks/bench_threads.py``.

    python ab_venvs.py PYTHON_A CACHE_A PYTHON_B CACHE_B [--envs 1024] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # benchmarks/
from bench_threads import SCRIPT, THREAD_VARS  # noqa: E402  (the same timed loop)


def rate(python: str, cache: str, envs: int, steps: int, env_id: str) -> float:
    env = {k: v for k, v in os.environ.items() if k not in THREAD_VARS}
    env["NUMBA_CACHE_DIR"] = cache
    out = subprocess.run(
        [python, "-c", SCRIPT, str(envs), str(steps), env_id],
        env=env,
        cwd="/",
        capture_output=True,
        text=True,
        check=True,
    )
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("python_a")
    parser.add_argument("cache_a")
    parser.add_argument("python_b")
    parser.add_argument("cache_b")
    parser.add_argument("--envs", type=int, default=1024)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"A = {args.python_a}, B = {args.python_b}")
    print("| env | steps | A env-steps/s | B env-steps/s | B / A | load before/after |")
    print("|---|---|---|---|---|---|")
    for env_id, steps in (("leakgym/PipeInspection-v0", 400), ("leakgym/PipeInspection-v1", 200)):
        before = os.getloadavg()[0]
        a, b = [], []
        for _ in range(args.repeats):
            a.append(rate(args.python_a, args.cache_a, args.envs, steps, env_id))
            b.append(rate(args.python_b, args.cache_b, args.envs, steps, env_id))
        ma, mb = statistics.median(a), statistics.median(b)
        print(
            f"| {env_id.split('/')[-1]} N={args.envs} | {steps} | {ma:,.0f} | {mb:,.0f} | {mb / ma:.3f} | "
            f"{before:.2f} / {os.getloadavg()[0]:.2f} |",
            flush=True,
        )
        print(f"<!-- runs: A {[round(x) for x in a]}, B {[round(x) for x in b]} -->", flush=True)


if __name__ == "__main__":
    main()
