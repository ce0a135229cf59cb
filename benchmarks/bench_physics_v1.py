"""Cost of the v1 physics in the compiled kernel: env-steps per second, v0 vs v1 config.

    python benchmarks/bench_physics_v1.py [--robots 256] [--seconds 3]

Each robot drives a sampled section at a constant command; one call is one control step
(20 sensor samples). Run it with the code before v1 on the path (PYTHONPATH) to compare v0's
cost before and after.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from leakgym.envs.config import ENV_VERSIONS, build_config
from leakgym.simulator import BatchSimulator


def steps_per_second(version: str, robots: int, seconds: float) -> float:
    params = build_config(version=version).simulator
    rng = np.random.default_rng(0)
    sim = BatchSimulator(params, robots)
    for i in range(robots):
        sim.load(i, params.sample_scenario(rng), position=1.0, speed=0.5)
    command = np.full(robots, 0.5 / params.robot.max_speed)
    sim.step(command)  # compile
    calls, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        sim.step(command)
        calls += 1
    return calls * robots / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=256)
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--quick", action="store_true", help="a smoke run: 64 robots, 0.2 s per row")
    args = parser.parse_args()
    if args.quick:
        args.robots, args.seconds = 64, 0.2
    for version in ENV_VERSIONS:
        print(
            f"{version}: {steps_per_second(version, args.robots, args.seconds):,.0f} env-steps/s ({args.robots} robots)"
        )


if __name__ == "__main__":
    main()
