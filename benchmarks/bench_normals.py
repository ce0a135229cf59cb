"""Benchmark: v3's ziggurat normals against v2's Box-Muller, side by side in one run.

Three measurements, each in alternating rounds (the median and best of ``--rounds``) so that
a machine whose speed drifts moves both sides alike:

* the counter-based normals alone, compiled, in normals/s;
* the full-model kernel (v1 physics: contact, envelope, noise, FSR) in drum substeps/s,
  for v2 and v3 (and v0 for reference), on 1 and on 2 threads;
* plain ``gym.make_vec`` with the matched filter, N = 1024, in decisions/s.

    python benchmarks/bench_normals.py            # about 3 minutes on 2 cores
    python benchmarks/bench_normals.py --quick

The load average is printed before and after each table; record figures only when it is
below 1 (the benchmark itself runs two threads).
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

import numba
import numpy as np

from leakgym.physics.noise import counter_normals
from leakgym.physics.ziggurat import counter_normals_ziggurat


@numba.njit(cache=True)
def _sum_normals(count, ziggurat):
    total = 0.0
    for j in range(count):
        c = np.uint64(j)
        if ziggurat:
            a, b = counter_normals_ziggurat(np.uint64(7), c, np.uint64(2))
        else:
            a, b = counter_normals(np.uint64(7), c, np.uint64(2))
        total += a + b
    return total


def _rounds(measure: dict, rounds: int) -> dict:
    """``{name: [rate per round]}`` of zero-argument rate functions, in alternating rounds."""
    rates = {name: [] for name in measure}
    for _ in range(rounds):
        for name, fn in measure.items():
            rates[name].append(fn())
    return rates


def _rate(x: float) -> str:
    return f"{x / 1e6:.2f} M" if x >= 1e6 else f"{x / 1e3:.1f} k"


def _print(title: str, unit: str, rates: dict, base: str) -> None:
    print(f"\n## {title} (load average {os.getloadavg()[0]:.2f})")
    print(f"| | median {unit} | best {unit} | median / {base} |")
    print("|---|---:|---:|---:|")
    ref = float(np.median(rates[base]))
    for name, values in rates.items():
        med = float(np.median(values))
        print(f"| {name} | {_rate(med)} | {_rate(max(values))} | {med / ref:.2f}x |")


def bench_normals(rounds: int, count: int) -> None:
    for z in (False, True):
        _sum_normals(10, z)

    def rate(z):
        start = time.perf_counter()
        _sum_normals(count, z)
        return 2 * count / (time.perf_counter() - start)

    _print(
        "Normals/s, compiled, one thread",
        "normals/s",
        _rounds({"Box-Muller (v0-v2)": lambda: rate(False), "ziggurat (v3)": lambda: rate(True)}, rounds),
        "Box-Muller (v0-v2)",
    )


def bench_kernel(rounds: int, seconds: float, sizes, threads) -> None:
    import bench_simulator as bench

    from leakgym.envs.config import build_config

    for n_threads in threads:
        numba.set_num_threads(n_threads)
        for n in sizes:
            measure = {}
            for version in ("v0", "v2", "v3"):
                params = build_config(version=version).simulator
                samples = max(2, 100_000 // n)
                sim = bench.loaded_simulator(params, n, samples)
                substeps = n * samples * params.timing.substeps_per_sample
                commands = np.full(n, 0.5)
                measure[version] = lambda sim=sim, substeps=substeps, commands=commands: (
                    substeps / bench.timed(lambda: sim.step(commands), seconds)
                )
            _print(
                f"Full-model drum substeps/s, N = {n}, {n_threads} thread(s)",
                "substeps/s",
                _rounds(measure, rounds),
                "v2",
            )
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)


def bench_make_vec(rounds: int, n: int, steps: int) -> None:
    import gymnasium as gym

    import leakgym  # noqa: F401  (registers the ids)

    warnings.filterwarnings("ignore", message=".*out of date")
    rng = np.random.default_rng(0)
    actions = [rng.uniform(0.2, 1.0, (n, 1)).astype(np.float32) for _ in range(steps)]
    measure = {}
    for version in ("v2", "v3"):
        env = gym.make_vec(f"leakgym/PipeInspection-{version}", num_envs=n)
        env.reset(seed=0)
        for a in actions[:5]:
            env.step(a)

        def rate(env=env):
            start = time.perf_counter()
            for a in actions:
                env.step(a)
            return n * len(actions) / (time.perf_counter() - start)

        measure[version] = rate
    _print(f"Plain gym.make_vec, matched filter, N = {n}", "decisions/s", _rounds(measure, rounds), "v2")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer rounds and sizes")
    parser.add_argument("--rounds", type=int, default=None, help="alternating rounds (default 7, quick 3)")
    args = parser.parse_args()
    rounds = args.rounds or (3 if args.quick else 7)
    print(
        f"# v3 (ziggurat) against v2 (Box-Muller): numba {numba.__version__}, "
        f"{numba.config.NUMBA_NUM_THREADS} threads; load average {os.getloadavg()[0]:.2f}"
    )
    bench_normals(rounds, 1_000_000 if args.quick else 4_000_000)
    bench_kernel(rounds, 0.3 if args.quick else 0.6, (1024,) if args.quick else (64, 1024, 4096), (1, 2))
    bench_make_vec(rounds, 1024, 20 if args.quick else 40)
    print(f"\n# load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
