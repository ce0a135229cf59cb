"""Benchmark of the simulator, the vector env and the SB3 adapter, measured side by side.

Run ``python benchmarks/bench_simulator.py`` (``--quick`` for a shorter run). Every figure
is measured in this run against its reference in the same run, because absolute times on
a shared machine mean little. Prints one table per measurement.
"""

from __future__ import annotations

import argparse
import gc
import math
import os
import resource
import sys
import time
import tracemalloc

import numpy as np

from leakgym.envs.config import ENV_VERSIONS
from leakgym.physics import kernel
from leakgym.physics.drum import drum_acceleration
from leakgym.physics.model_params import NoiseParams, SensorParams, TimingParams
from leakgym.scenario import ScenarioParams
from leakgym.simulator import BatchSimulator, SimulatorParams


VERSION = "v0"  # --version: the environment version whose physics and task are measured


def full_params() -> SimulatorParams:
    """The full simulation model of ``VERSION`` (contact, noise, FSR and, for v1, the envelope)."""
    from leakgym.envs.config import build_config

    return build_config(version=VERSION).simulator


def timed(fn, min_seconds: float) -> float:
    """Seconds per call of ``fn``, repeated for at least ``min_seconds`` after a warm-up call."""
    fn()
    calls, start = 0, time.perf_counter()
    while True:
        fn()
        calls += 1
        elapsed = time.perf_counter() - start
        if elapsed >= min_seconds:
            return elapsed / calls


def python_rk4_loop(n_envs: int, substeps: int, params) -> None:
    """The reference: a per-environment pure-Python RK4 loop of the same Eq. 12 model."""
    lumped = params.lumped()
    p = [
        float(getattr(lumped, f)[0])
        for f in (
            "k_ss",
            "k_sc",
            "k_cc",
            "b_ss",
            "b_sc",
            "b_cc",
            "inertia_xx",
            "inertia_yy",
            "bearing_damping_theta",
            "bearing_damping_psi",
        )
    ]
    h = TimingParams().substep_s
    for _ in range(n_envs):
        th, thd, ps, psd = 0.01, 0.0, -0.01, 0.0
        for _ in range(substeps):
            k1a, k1b = drum_acceleration(th, thd, ps, psd, 0.0, 0.0, *p)
            k2a, k2b = drum_acceleration(
                th + 0.5 * h * thd, thd + 0.5 * h * k1a, ps + 0.5 * h * psd, psd + 0.5 * h * k1b, 0.0, 0.0, *p
            )
            k3a, k3b = drum_acceleration(
                th + 0.5 * h * (thd + 0.5 * h * k1a),
                thd + 0.5 * h * k2a,
                ps + 0.5 * h * (psd + 0.5 * h * k1b),
                psd + 0.5 * h * k2b,
                0.0,
                0.0,
                *p,
            )
            k4a, k4b = drum_acceleration(
                th + h * (thd + 0.5 * h * k2a),
                thd + h * k3a,
                ps + h * (psd + 0.5 * h * k2b),
                psd + h * k3b,
                0.0,
                0.0,
                *p,
            )
            th, ps = th + h * (thd + h * (k1a + k2a + k3a) / 6.0), ps + h * (psd + h * (k1b + k2b + k3b) / 6.0)
            thd += h * (k1a + 2 * k2a + 2 * k3a + k4a) / 6.0
            psd += h * (k1b + 2 * k2b + 2 * k3b + k4b) / 6.0


BARE = SimulatorParams(
    noise=NoiseParams.off(),
    sensor=SensorParams(fsr_effects=False),
    scenario=ScenarioParams(joints=False, deposits=False, leak_count_range=(0, 0)),
)


def loaded_simulator(params: SimulatorParams, n: int, samples: int) -> BatchSimulator:
    sim = BatchSimulator(params, n, samples_per_step=samples)
    rng = np.random.default_rng(0)
    for i in range(n):
        sim.load(i, params.sample_scenario(rng), speed=0.6)
    return sim


def bench_substeps(sizes, seconds: float) -> None:
    print(
        f"\n## Drum substeps/s (float64 RK4, {TimingParams().substep_s:g} s substep), "
        "compiled batch vs per-env Python loop"
    )
    print(
        "| N | compiled, drum only | compiled, full model (contact, noise, FSR) | Python RK4 loop "
        "| speed-up (drum only) |"
    )
    print("|---:|---:|---:|---:|---:|")
    loop_rate = 20 * 200 / timed(lambda: python_rk4_loop(20, 200, BARE.drum), seconds)
    for n in sizes:
        samples = max(2, 100_000 // n)  # ~ 200k substeps per call keeps the call overhead small
        rates = []
        for params in (BARE, full_params()):
            sim = loaded_simulator(params, n, samples)
            commands = np.full(n, 0.5)
            substeps = n * samples * params.timing.substeps_per_sample
            rates.append(substeps / timed(lambda: sim.step(commands), seconds))
        print(
            f"| {n} | {rates[0] / 1e6:.2f} M | {rates[1] / 1e6:.2f} M | {loop_rate / 1e3:.1f} k | "
            f"{rates[0] / loop_rate:,.0f}x |"
        )


def bench_vector_env(sizes, seconds: float) -> None:
    import gymnasium as gym

    from leakgym.envs.pipe_inspection import PipeInspectionEnv
    from leakgym.envs.vector import PipeInspectionVectorEnv

    print("\n## Env-steps/s with the matched-filter detector in the loop (20 ms control steps)")
    print("| N | native VectorEnv | SyncVectorEnv of single envs | ratio |")
    print("|---:|---:|---:|---:|")
    for n in sizes:
        native = PipeInspectionVectorEnv(n, version=VERSION)
        native.reset(seed=0)
        actions = np.full((n, 1), 0.6, dtype=np.float32)
        native_rate = n / timed(lambda: native.step(actions), seconds)
        if n <= 256:
            sync = gym.vector.SyncVectorEnv([lambda: PipeInspectionEnv(version=VERSION) for _ in range(n)])
            sync.reset(seed=0)
            sync_rate = n / timed(lambda: sync.step(actions), seconds)
            print(f"| {n} | {native_rate:,.0f} | {sync_rate:,.0f} | {native_rate / sync_rate:.1f}x |")
        else:
            print(f"| {n} | {native_rate:,.0f} | (not run: {n} single envs) | |")


def bench_ppo(n_envs: int, timesteps: int) -> None:
    import gymnasium as gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from leakgym.detectors.factory import make_detector
    from leakgym.sb3 import PipeInspectionSB3VecEnv

    # One detector for every env, calibrated before the clock starts (both sides share it).
    detector = make_detector(None, full_params())
    print(f"\n## SB3 PPO training fps ({n_envs} envs, {timesteps} steps, n_steps=128)")
    print("| vec env | env-steps/s | ratio |")
    print("|---|---:|---:|")
    rates = {}
    for name, factory in (
        (
            "PipeInspectionSB3VecEnv (batched core)",
            lambda: PipeInspectionSB3VecEnv(n_envs, seed=0, detector=detector, version=VERSION),
        ),
        (
            "DummyVecEnv of single envs",
            lambda: DummyVecEnv([lambda: gym.make(f"leakgym/PipeInspection-{VERSION}", detector=detector)] * n_envs),
        ),
    ):
        env = factory()
        model = PPO("MlpPolicy", env, n_steps=128, batch_size=512, seed=0, device="cpu")
        model.learn(128 * n_envs)  # warm-up: torch and numba first-call costs stay off the clock
        start = time.perf_counter()
        model.learn(timesteps, reset_num_timesteps=False)
        rates[name] = timesteps / (time.perf_counter() - start)
    base = rates["DummyVecEnv of single envs"]
    for name, rate in rates.items():
        print(f"| {name} | {rate:,.0f} | {rate / base:.1f}x |")


def bench_memory(steps_list) -> None:
    from leakgym.envs.vector import PipeInspectionVectorEnv

    print("\n## Peak traced memory vs episode length (native vector env, N = 64)")
    print("| env-steps per sub-env | peak traced memory during stepping |")
    print("|---:|---:|")
    for steps in steps_list:
        env = PipeInspectionVectorEnv(
            64, version=VERSION, episode={"max_time_s": 10_000.0}, scenario={"section_length": 10_000.0}
        )
        env.reset(seed=0)
        actions = np.full((64, 1), 0.05, dtype=np.float32)
        gc.collect()
        tracemalloc.start()
        for _ in range(steps):
            env.step(actions)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        print(f"| {steps} | {peak / 2**20:.2f} MiB |")


def bench_long_rollout(total_steps: int, n: int) -> None:
    from leakgym.envs.vector import PipeInspectionVectorEnv

    print(f"\n## Randomised rollout: {total_steps:,} env-steps over N = {n}")
    env = PipeInspectionVectorEnv(n, version=VERSION)
    obs, _ = env.reset(seed=123)
    rng = np.random.default_rng(0)
    space = env.single_observation_space
    bad = outside = 0
    start = time.perf_counter()
    for _ in range(math.ceil(total_steps / n)):
        actions = rng.uniform(-1.0, 1.0, size=(n, 1)).astype(np.float32)
        obs, *_ = env.step(actions)
        bad += int((~np.isfinite(obs)).any(axis=1).sum())
        outside += int(((obs < space.low) | (obs > space.high)).any(axis=1).sum())
    elapsed = time.perf_counter() - start
    print(
        f"non-finite observations: {bad}; outside the observation space: {outside}; "
        f"{total_steps / elapsed:,.0f} env-steps/s; "
        f"max RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB"
    )
    if bad or outside:
        sys.exit(1)


class _Stopwatch:
    """Seconds spent in the simulator and in the detector of one env, by wrapping both calls."""

    def __init__(self, env) -> None:
        self.seconds = {"sim": 0.0, "detector": 0.0}
        core = env.core
        self._restore = [
            (core.sim, "step", core.sim.__dict__.get("step")),
            (core.detector, "score_windows", core.detector.__dict__.get("score_windows")),
        ]
        core.sim.step = self._timed("sim", core.sim.step)
        core.detector.score_windows = self._timed("detector", core.detector.score_windows)

    def close(self) -> None:
        """Unwrap the calls (the detector may be shared with other envs)."""
        for owner, name, before in self._restore:
            if before is None:
                delattr(owner, name)
            else:
                setattr(owner, name, before)

    def _timed(self, name, fn):
        def call(*args, **kwargs):
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds[name] += time.perf_counter() - start

        return call


def _timed_steps(env, n: int, seconds: float, rng: np.random.Generator) -> tuple[float, str, int]:
    """Seconds per ``env.step`` under random speed commands (after a warm-up step), the
    shares of the simulator, the detector and the rest in them (table cells), and the
    number of episodes that ended during them."""
    actions = rng.uniform(0.2, 1.0, size=(n, 1)).astype(np.float32)
    env.step(actions)
    watch = _Stopwatch(env)
    calls, ended, start = 0, 0, time.perf_counter()
    while True:
        actions = rng.uniform(0.2, 1.0, size=(n, 1)).astype(np.float32)
        _, _, terminated, truncated, _ = env.step(actions)
        ended += int(np.count_nonzero(terminated | truncated))
        calls += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            watch.close()
            sim, det = watch.seconds["sim"] / elapsed, watch.seconds["detector"] / elapsed
            split = f"{100 * sim:.0f} % | {100 * det:.0f} % | {100 * max(1.0 - sim - det, 0.0):.0f} %"
            return elapsed / calls, split, ended


def bench_scaling(sizes, seconds: float) -> None:
    """How the cost of a native vector-env step grows with N, with the episode length and
    with the number of pipe features per section (random commands in [0.2, 1])."""
    from leakgym.envs.vector import PipeInspectionVectorEnv

    print("\n## Scaling with N (native vector env, matched filter, random commands)")
    print("| N | env-steps/s | us per env-step | simulator | detector | rest (episode logic, obs, resets) |")
    print("|---:|---:|---:|---:|---:|---:|")
    for n in sizes:
        env = PipeInspectionVectorEnv(n, version=VERSION)
        env.reset(seed=0)
        per_step, split, _ = _timed_steps(env, n, seconds, np.random.default_rng(0))
        print(f"| {n} | {n / per_step:,.0f} | {1e6 * per_step / n:.2f} | {split} |")
        del env
        gc.collect()

    n = 256
    print(f"\n## Scaling with the episode length (N = {n}; section length and time limit scaled together)")
    print(
        "| section length | time limit | episodes ended while timed | env-steps/s | us per env-step "
        "| simulator | detector | rest |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    for length in (4.0, 16.0, 64.0, 256.0):
        env = PipeInspectionVectorEnv(
            n, version=VERSION, scenario={"section_length": length}, episode={"max_time_s": 10.0 * length}
        )
        env.reset(seed=0)
        per_step, split, ended = _timed_steps(env, n, seconds, np.random.default_rng(0))
        print(
            f"| {length:g} m | {10 * length:g} s | {ended} | {n / per_step:,.0f} | {1e6 * per_step / n:.2f} | {split} |"
        )

    print("\n## Scaling with the pipe features per section (24 m sections, joints every d m)")
    print(
        f"| joint spacing | features per section (max) | drum substeps/s, full model, N = 1024 | env-steps/s, N = {n} |"
    )
    print("|---:|---:|---:|---:|")
    from leakgym.envs.config import build_config

    for spacing in (6.0, 1.5, 0.375, 0.1):
        params = build_config(version=VERSION, scenario={"joint_spacing": spacing}).simulator
        samples = 100
        sim = loaded_simulator(params, 1024, samples)
        commands = np.full(1024, 0.5)
        rate = 1024 * samples * params.timing.substeps_per_sample / timed(lambda: sim.step(commands), seconds)
        env = PipeInspectionVectorEnv(n, version=VERSION, scenario={"joint_spacing": spacing})
        env.reset(seed=0)
        per_step, _, _ = _timed_steps(env, n, seconds, np.random.default_rng(0))
        print(f"| {spacing:g} m | {params.scenario.max_features} | {rate / 1e6:.2f} M | {n / per_step:,.0f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short timings, smaller sizes")
    parser.add_argument(
        "--only",
        choices=("substeps", "vector", "scaling", "ppo", "memory", "rollout"),
        nargs="+",
        default=None,
        help="run only these measurements (in the order of the full run)",
    )
    parser.add_argument(
        "--version",
        choices=ENV_VERSIONS,
        default="v1",
        help="environment version whose physics and task are measured (default v1)",
    )
    args = parser.parse_args()
    global VERSION
    VERSION = args.version
    seconds = 0.2 if args.quick else 2.0
    import numba

    load = os.getloadavg()
    print(
        f"# leakgym benchmark, PipeInspection-{VERSION} (numba {numba.__version__}, {numba.get_num_threads()} "
        f"threads, parallel kernel from N >= {kernel.PARALLEL_MIN_BATCH}; load average {load[0]:.2f})"
    )
    runs = {
        "substeps": lambda: bench_substeps((1, 64, 1024) if args.quick else (1, 64, 1024, 4096, 16384), seconds),
        "vector": lambda: bench_vector_env((64, 1024) if not args.quick else (64,), seconds),
        "scaling": lambda: bench_scaling(
            (1, 4, 16, 64, 256, 1024, 4096, 16384) if not args.quick else (1, 16, 256), seconds
        ),
        "ppo": lambda: bench_ppo(16 if args.quick else 64, 2048 if args.quick else 32768),
        "memory": lambda: bench_memory((250, 1000, 4000) if not args.quick else (200,)),
        "rollout": lambda: bench_long_rollout(20_000 if args.quick else 1_000_000, 1024),
    }
    for name, run in runs.items():
        if args.only is None or name in args.only:
            run()


if __name__ == "__main__":
    main()
