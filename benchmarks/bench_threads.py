"""Does a plain user script get the full env-step rate without thread variables?

Runs the same ``gym.make_vec(..., num_envs=N)`` script in fresh subprocesses, once with the
shell as a user has it (no thread variables) and once with ``OPENBLAS_NUM_THREADS=1`` set,
alternating so both see the same machine load, and prints the rates side by side. leakgym
limits BLAS to one thread around its own small solves (``leakgym.threads``), so the two
should agree. Every robot drives the same command, so a batch's windows share one speed bin:
the case where OpenBLAS threaded the products of batches below 64 rows before the limit
covered them (``--envs 16 48 1024 --detector pretrained`` shows it with LeakNet).

    python benchmarks/bench_threads.py [--envs 1024 ...] [--steps 200] [--repeats 3] [--detector NAME]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys

SCRIPT = r"""
import sys, time, warnings
import numpy as np, gymnasium as gym
import leakgym  # noqa: F401
warnings.simplefilter("ignore")
n, k = int(sys.argv[1]), int(sys.argv[2])
kwargs = {"detector": sys.argv[4]} if len(sys.argv) > 4 else {}
env = gym.make_vec(sys.argv[3], num_envs=n, **kwargs)
env.reset(seed=0)
a = np.full((n, 1), 0.5, dtype=np.float32)
for _ in range(20):
    env.step(a)
t = time.perf_counter()
for _ in range(k):
    env.step(a)
print(n * k / (time.perf_counter() - t))
"""

THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


def rate(envs: int, steps: int, env_id: str, extra: dict[str, str], detector: str | None = None) -> float:
    env = {k: v for k, v in os.environ.items() if k not in THREAD_VARS}
    env.update(extra)
    command = [sys.executable, "-c", SCRIPT, str(envs), str(steps), env_id] + ([detector] if detector else [])
    out = subprocess.run(command, env=env, capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", type=int, nargs="+", default=[1024], help="batch sizes (default 1024)")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--env-id", default="leakgym/PipeInspection-v0")
    parser.add_argument("--detector", default=None, help="the envs' detector (default the version's)")
    parser.add_argument("--quick", action="store_true", help="a smoke run: 64 envs, 20 steps, one repeat")
    args = parser.parse_args(argv)
    if args.quick:
        args.envs, args.steps, args.repeats = [64], 20, 1
    rows = []
    for envs in args.envs:
        plain, pinned = [], []
        for _ in range(args.repeats):
            plain.append(rate(envs, args.steps, args.env_id, {}, args.detector))
            pinned.append(rate(envs, args.steps, args.env_id, {"OPENBLAS_NUM_THREADS": "1"}, args.detector))
        rows.append((envs, statistics.median(plain), statistics.median(pinned)))
    load = os.getloadavg()
    detector = f", detector {args.detector}" if args.detector else ""
    print(
        f"{args.env_id}{detector}, {args.steps} steps, median of {args.repeats} "
        f"(load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f})"
    )
    print("| N | no thread variables, env-steps/s | OPENBLAS_NUM_THREADS=1 | plain / pinned |")
    print("|---:|---:|---:|---:|")
    for envs, plain_rate, pinned_rate in rows:
        print(f"| {envs} | {plain_rate:,.0f} | {pinned_rate:,.0f} | {plain_rate / pinned_rate:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
