"""Side-by-side env-step rates of two checkouts (main and a branch), alternating runs.

Each run is a fresh subprocess with the checkout first on ``PYTHONPATH`` and no thread
variables set (a plain user script): ``gym.make_vec(id, num_envs=N)``, constant action 0.5,
20 warm-up steps, then ``--steps`` timed steps (the loop of ``benchmarks/bench_threads.py``).

    python ab_make_vec.py BASE_CHECKOUT BRANCH_CHECKOUT [--envs 1024] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # benchmarks/
from bench_threads import SCRIPT as _RATE_SCRIPT, THREAD_VARS  # noqa: E402  (the same timed loop)

# ... printing which checkout it imported, so that each side can be checked
SCRIPT = _RATE_SCRIPT.replace("print(n * k", "print(leakgym.__file__, n * k")
assert SCRIPT != _RATE_SCRIPT, "bench_threads.SCRIPT no longer ends in the print this patches"


def rate(checkout: str, envs: int, steps: int, env_id: str) -> float:
    env = {k: v for k, v in os.environ.items() if k not in THREAD_VARS}
    env["PYTHONPATH"] = checkout
    # From a neutral folder: ``python -c`` puts the working directory first on sys.path.
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(envs), str(steps), env_id],
        env=env,
        cwd="/",
        capture_output=True,
        text=True,
        check=True,
    )
    where, value = out.stdout.strip().splitlines()[-1].split()
    assert where.startswith(checkout), (where, checkout)
    return float(value)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("base")
    parser.add_argument("branch")
    parser.add_argument("--envs", type=int, default=1024)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"| env | steps | main env-steps/s | branch env-steps/s | ratio | load before/after |")
    print("|---|---|---|---|---|---|")
    for env_id, steps in (("leakgym/PipeInspection-v0", 400), ("leakgym/PipeInspection-v1", 200)):
        before = os.getloadavg()[0]
        base, branch = [], []
        for _ in range(args.repeats):
            base.append(rate(args.base, args.envs, steps, env_id))
            branch.append(rate(args.branch, args.envs, steps, env_id))
        b, f = statistics.median(base), statistics.median(branch)
        print(
            f"| {env_id.split('/')[-1]} N={args.envs} | {steps} | {b:,.0f} | {f:,.0f} | {f / b:.3f} | "
            f"{before:.2f} / {os.getloadavg()[0]:.2f} |",
            flush=True,
        )
        print(f"<!-- runs: main {[round(x) for x in base]}, branch {[round(x) for x in branch]} -->", flush=True)


if __name__ == "__main__":
    main()
