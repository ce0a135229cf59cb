"""v4's robots-innermost kernel against v3's per-robot one, side by side in one process.

Run ``python benchmarks/bench_lanes.py`` (``--quick`` for shorter rounds). Each row measures
both layouts in alternating rounds and keeps the best round of each, so a shared machine's
drift hits both alike; the load average is printed with every table. The physics of each pair
is the same (v3 and v4 differ only in ``timing.kernel_layout``).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numba
import numpy as np

from bench_simulator import BARE, loaded_simulator  # this folder is on sys.path when run as a script
from leakgym.envs.config import build_config
from leakgym.physics.model_params import TimingParams

LAYOUTS = ("per_robot", "robots_innermost")


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _best_rates(makers, seconds: float, rounds: int) -> list[float]:
    """Best calls/s of each ``step`` over alternating ``rounds``."""
    steps = [make() for make in makers]
    best = [0.0] * len(steps)
    for _ in range(rounds):
        for k, step in enumerate(steps):
            step()
            calls, start = 0, time.perf_counter()
            while time.perf_counter() - start < seconds:
                step()
                calls += 1
            best[k] = max(best[k], calls / (time.perf_counter() - start))
    return best


def bench_kernel(sizes, threads, seconds: float, rounds: int) -> None:
    print(f"\n## Drum substeps/s, per-robot (v3) against robots-innermost (v4) kernel; load {_load()}")
    print("| model | threads | N | per robot | robots innermost | ratio |")
    print("|---|---:|---:|---:|---:|---:|")
    samples = 40
    models = {
        "v1 physics (v3 / v4)": [build_config(version=v).simulator for v in ("v3", "v4")],
        "drum only": [dataclasses.replace(BARE, timing=TimingParams(kernel_layout=layout)) for layout in LAYOUTS],
    }
    previous = numba.get_num_threads()
    try:
        for name, pair in models.items():
            for t in threads:
                numba.set_num_threads(t)
                for n in sizes:
                    commands = np.full(n, 0.5)

                    def maker(params, n=n, commands=commands):
                        sim = loaded_simulator(params, n, samples)
                        return lambda: sim.step(commands)

                    rates = _best_rates([lambda p=p: maker(p) for p in pair], seconds, rounds)
                    substeps = n * samples * pair[0].timing.substeps_per_sample
                    a, b = (r * substeps / 1e6 for r in rates)
                    print(f"| {name} | {t} | {n} | {a:.2f} M | {b:.2f} M | {b / a:.2f}x |")
    finally:
        numba.set_num_threads(previous)


def bench_envs(seconds: float, rounds: int) -> None:
    import gymnasium as gym

    import leakgym  # noqa: F401  (registers the ids)
    from leakgym.envs.pipe_inspection import PipeInspectionEnv
    from leakgym.envs.vector import PipeInspectionVectorEnv

    print(f"\n## Env-steps/s with the matched filter, v3 against v4; load {_load()}")
    print("| measure | v3 | v4 | v4 / v3 |")
    print("|---|---:|---:|---:|")

    def native(version, n):
        env = PipeInspectionVectorEnv(n, version=version)
        env.reset(seed=0)
        actions = np.full((n, 1), 0.6, dtype=np.float32)
        return lambda: env.step(actions)

    def sync(version, n):
        env = gym.vector.SyncVectorEnv([lambda: PipeInspectionEnv(version=version) for _ in range(n)])
        env.reset(seed=0)
        actions = np.full((n, 1), 0.6, dtype=np.float32)
        return lambda: env.step(actions)

    def make_vec(version, n):
        env = gym.make_vec(f"leakgym/PipeInspection-{version}", num_envs=n)
        env.reset(seed=0)
        actions = np.full((n, 1), 0.6, dtype=np.float32)
        return lambda: env.step(actions)

    rows = {}
    for label, factory, n in (
        ("native VectorEnv, N = 64", native, 64),
        ("SyncVectorEnv of single envs, N = 64", sync, 64),
        ("plain `gym.make_vec`, N = 1024", make_vec, 1024),
    ):
        rates = _best_rates([lambda v=v: factory(v, n) for v in ("v3", "v4")], seconds, rounds)
        rows[label] = [r * n for r in rates]
        a, b = rows[label]
        print(f"| {label} | {a:,.0f} | {b:,.0f} | {b / a:.2f}x |")
    ratios = [rows["native VectorEnv, N = 64"][k] / rows["SyncVectorEnv of single envs, N = 64"][k] for k in (0, 1)]
    print(f"| native / SyncVectorEnv at N = 64 | {ratios[0]:.1f}x | {ratios[1]:.1f}x | |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter rounds, fewer sizes")
    parser.add_argument("--only", choices=("kernel", "envs"), nargs="+", default=("kernel", "envs"))
    args = parser.parse_args()
    seconds, rounds = (0.1, 2) if args.quick else (0.8, 5)
    sizes = (64, 1024) if args.quick else (1, 64, 1024, 4096, 16384)
    print(f"# bench_lanes.py, numba {numba.__version__}, {numba.config.NUMBA_NUM_THREADS} threads available")
    if "kernel" in args.only:
        bench_kernel(sizes, (1, numba.config.NUMBA_NUM_THREADS), seconds, rounds)
    if "envs" in args.only:
        bench_envs(seconds, rounds)


if __name__ == "__main__":
    main()
