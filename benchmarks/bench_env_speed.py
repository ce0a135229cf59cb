"""Benchmark: decisions/s where third-party code steps leakgym, side by side with Gymnasium and the kernel.

Run ``python -m benchmarks.bench_env_speed`` (a few minutes on 2 cores; ``--quick`` for a
smoke run of a few seconds). In one process, with the matched filter and with
``detector="pretrained"`` (LeakNet) in the loop, it measures

* the single env (``gym.make`` of the recommended id) against Gymnasium's ``Pendulum-v1``;
* ``gymnasium.vector.SyncVectorEnv`` of 8 single envs;
* the native vector env at each ``--sizes`` N, and the compiled kernel alone on the same
  substeps (the simulator's arrays of that env, advanced ``decision_steps`` control steps a
  decision with preallocated outputs), with their ratio;
* SB3 PPO training fps on the SB3 adapter (``--ppo-envs`` robots);
* with ``--breakdown``, the cost per part of a decision in µs (kernel, each step's state
  from a decision's run, window push, detector, the compiled episode logic, alarm matching,
  observation, the rest of the env shell), single env and native N = ``--breakdown-n``.
  Each part is timed around its call, so the parts carry the timer's own cost (well under
  a µs per call).

``--decision-batch-max-robots`` moves the size up to which an env runs a decision in one
kernel call and one detector call (0: every env step by step), to compare the two paths at
one N.

The kernel-alone figures hold the samples per call at the env's (one control step), so the
cost per robot-substep compares across N. ``bench_simulator.py --only substeps`` instead gives
each call ``100_000 // N`` samples (24 at N = 4096, 6 at N = 16384), so its per-substep cost
at large N also carries each robot's per-call setup (block work arrays, noise normals,
feature bisection, FSR calibration) over 4x fewer samples.

Rates are the best of ``--rounds`` rounds of at least ``--seconds`` each. Commands are
uniform in [0.2, 1]; episodes that end are reset (single envs) or autoreset (vector envs),
inside the timed loop, as a training loop pays them. The result goes to
``benchmarks/results/bench_env_speed.json`` (``--quick``: ``bench_env_speed_quick.json`` in the
system's temporary folder, unless ``--out`` names one) with the command, the commit and the
machine block of ``benchmarks._result``.
"""

from __future__ import annotations

import argparse
import copy
import math
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from benchmarks._result import write_result

ENV_ID = "leakgym/PipeInspection-v4"
DETECTORS = {"matched_filter": None, "pretrained": "pretrained"}
SIZES = (1, 16, 64, 256, 1024, 4096, 16384)
QUICK_SIZES = (1, 16)


def best_rate(step: Callable[[], int], seconds: float, rounds: int) -> float:
    """Best over ``rounds`` of (units ``step`` reports) per second, each round at least ``seconds`` long."""
    step()  # first call: compilation and caches off the clock
    best = 0.0
    for _ in range(rounds):
        done, start = 0, time.perf_counter()
        while True:
            done += step()
            elapsed = time.perf_counter() - start
            if elapsed >= seconds:
                break
        best = max(best, done / elapsed)
    return best


def _commands(shape, seed: int = 0, count: int = 64) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(0.2, 1.0, size=shape).astype(np.float32) for _ in range(count)]


def single_stepper(env) -> Callable[[], int]:
    """One decision of a single (Gymnasium API) env per call, resetting finished episodes."""
    actions = _commands(env.action_space.shape)
    state = {"k": 0}
    env.reset(seed=0)

    def step() -> int:
        a = actions[state["k"] % len(actions)]
        state["k"] += 1
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
        return 1

    return step


def vector_stepper(env, n: int) -> Callable[[], int]:
    """One decision of every sub-env of a Gymnasium vector env (autoreset) per call."""
    actions = _commands((n, 1))
    state = {"k": 0}
    env.reset(seed=0)

    def step() -> int:
        env.step(actions[state["k"] % len(actions)])
        state["k"] += 1
        return n

    return step


def kernel_stepper(env) -> Callable[[], int]:
    """The compiled kernel alone on a copy of a native vector env's simulator: one decision
    (``decision_steps`` control steps) of every robot per call, outputs preallocated."""
    from leakgym.physics import kernel

    core = env.core if hasattr(env, "core") else env.unwrapped.core
    sim = copy.deepcopy(core.sim)
    n, steps = sim.n, core.decision_steps
    shape = (n, sim.samples_per_step, 2)
    forces, kinematics, truth = np.empty(shape), np.empty(shape), np.empty(shape)
    active = np.ones(n, dtype=bool)
    commands = np.full(n, 0.6)

    def step() -> int:
        for _ in range(steps):
            kernel.advance_batch(
                sim.drum_state,
                sim.robot_state,
                sim.counters,
                sim.keys,
                sim.drum_table,
                sim.section_table,
                sim.features,
                commands,
                sim.model,
                active,
                forces,
                kinematics,
                truth,
            )
        return n

    return step


def substeps_per_decision(core) -> int:
    """RK4 substeps a robot takes per decision."""
    timing = core.config.simulator.timing
    return core.decision_steps * core.sim.samples_per_step * timing.substeps_per_sample


def bench_single(detector, seconds: float, rounds: int) -> dict:
    import gymnasium as gym

    import leakgym  # noqa: F401  (registers the environments)

    pendulum = gym.make("Pendulum-v1")
    env = gym.make(ENV_ID, detector=detector)
    out = {
        "pendulum_v1_decisions_per_s": best_rate(single_stepper(pendulum), seconds, rounds),
        "single_decisions_per_s": best_rate(single_stepper(env), seconds, rounds),
    }
    out["single_over_pendulum"] = out["single_decisions_per_s"] / out["pendulum_v1_decisions_per_s"]
    env.close()
    pendulum.close()
    return out


def bench_sync(detector, n: int, seconds: float, rounds: int) -> dict:
    import gymnasium as gym

    import leakgym  # noqa: F401

    env = gym.vector.SyncVectorEnv([lambda: gym.make(ENV_ID, detector=detector) for _ in range(n)])
    rate = best_rate(vector_stepper(env, n), seconds, rounds)
    env.close()
    return {"n": n, "decisions_per_s": rate}


def bench_native(detector, sizes, seconds: float, rounds: int) -> list[dict]:
    import gymnasium as gym

    import leakgym  # noqa: F401

    rows = []
    for n in sizes:
        env = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", detector=detector)
        native = best_rate(vector_stepper(env, n), seconds, rounds)
        core = env.unwrapped.core if hasattr(env, "unwrapped") else env.core
        alone = best_rate(kernel_stepper(env), seconds, rounds)
        substeps = substeps_per_decision(core)
        rows.append(
            {
                "n": n,
                "decisions_per_s": native,
                "kernel_alone_decisions_per_s": alone,
                "step_over_kernel": alone / native,
                "kernel_substeps_per_s": alone * substeps,
                "ns_per_robot_substep_kernel": 1e9 / (alone * substeps),
                "ns_per_robot_substep_step": 1e9 / (native * substeps),
            }
        )
        env.close()
    return rows


def bench_ppo(detector, n_envs: int, timesteps: int) -> dict:
    from stable_baselines3 import PPO

    from leakgym.sb3 import PipeInspectionSB3VecEnv

    env = PipeInspectionSB3VecEnv(n_envs, seed=0, detector=detector, version="v4")
    n_steps = max(8, min(128, timesteps // n_envs))
    model = PPO("MlpPolicy", env, n_steps=n_steps, batch_size=min(512, n_steps * n_envs), seed=0, device="cpu")
    model.learn(n_steps * n_envs)  # warm-up: torch and numba first calls off the clock
    start = time.perf_counter()
    model.learn(timesteps, reset_num_timesteps=False)
    fps = timesteps / (time.perf_counter() - start)
    env.close()
    return {"n_envs": n_envs, "timesteps": timesteps, "n_steps": n_steps, "fps": fps}


# -- cost per part of a decision ----------------------------------------------------------
PARTS = ("kernel", "step_ends", "push_windows", "detector", "episode_logic", "alarm_matching", "observation")


class _PartTimer:
    """Wraps the calls a decision makes, adding each one's wall time to its part."""

    def __init__(self) -> None:
        self.totals = dict.fromkeys(PARTS, 0.0)
        self._undo: list[Callable[[], None]] = []

    def wrap(self, owner, name: str, part: str) -> None:
        if not hasattr(owner, name):  # a leakgym without this call (an earlier checkout)
            return
        original = getattr(owner, name)
        totals = self.totals

        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                totals[part] += time.perf_counter() - start

        had_own = name in vars(owner) if hasattr(owner, "__dict__") else False
        setattr(owner, name, timed)
        self._undo.append(lambda: setattr(owner, name, original) if had_own else delattr(owner, name))

    def undo(self) -> None:
        while self._undo:
            self._undo.pop()()


def breakdown(env, n: int, decisions: int, vector: bool) -> dict:
    """µs per decision of each part of the step, and of the whole step, over ``decisions`` decisions."""
    from leakgym.envs import episode

    core = env.unwrapped.core if hasattr(env, "unwrapped") and hasattr(env.unwrapped, "core") else env.core
    step = vector_stepper(env, n) if vector else single_stepper(env)
    for _ in range(20):
        step()
    timer = _PartTimer()
    # The kernel call of both the per-step and the decision path (step() on a leakgym without advance()).
    timer.wrap(core.sim, "advance" if hasattr(core.sim, "advance") else "step", "kernel")
    timer.wrap(episode, "decision_ends", "step_ends")
    timer.wrap(core.state, "push_samples", "push_windows")
    timer.wrap(core.state, "push_decision", "push_windows")
    timer.wrap(core.detector, "score_windows", "detector")
    timer.wrap(core, "_decision_ends", "step_ends")  # the core's own calls of the compiled logic, where it has them
    for name in ("detection_step", "reward_step", "decision_logic"):
        timer.wrap(episode, name, "episode_logic")
        timer.wrap(core, f"_{name}", "episode_logic")
    timer.wrap(core, "_alarms", "alarm_matching")
    timer.wrap(core, "observe", "observation")
    try:
        start = time.perf_counter()
        for _ in range(decisions):
            step()
        total = time.perf_counter() - start
    finally:
        timer.undo()
    parts = {part: 1e6 * value / decisions for part, value in timer.totals.items()}
    parts["rest_of_shell"] = 1e6 * total / decisions - sum(parts.values())
    return {"n": n, "decisions": decisions, "us_per_step": 1e6 * total / decisions, "us_per_part": parts}


def bench_breakdown(detector, n: int, decisions: int) -> dict:
    import gymnasium as gym

    import leakgym  # noqa: F401

    single = gym.make(ENV_ID, detector=detector)
    native = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", detector=detector)
    out = {"single": breakdown(single, 1, decisions, vector=False), "native": breakdown(native, n, decisions, True)}
    single.close()
    native.close()
    return out


def _print_summary(results: dict) -> None:
    for name, figures in results["detectors"].items():
        print(f"\n## {name}")
        if "single" in figures:
            s = figures["single"]
            print(
                f"single env {s['single_decisions_per_s']:,.0f} decisions/s; Pendulum-v1 "
                f"{s['pendulum_v1_decisions_per_s']:,.0f} ({s['single_over_pendulum']:.2f}x)"
            )
        if "sync" in figures:
            print(f"SyncVectorEnv({figures['sync']['n']}): {figures['sync']['decisions_per_s']:,.0f} decisions/s")
        if "native" in figures:
            print("| N | native decisions/s | kernel alone | step / kernel | ns per robot-substep (kernel) |")
            print("|---:|---:|---:|---:|---:|")
            for row in figures["native"]:
                print(
                    f"| {row['n']} | {row['decisions_per_s']:,.0f} | {row['kernel_alone_decisions_per_s']:,.0f} | "
                    f"{row['step_over_kernel']:.2f}x | {row['ns_per_robot_substep_kernel']:.1f} |"
                )
        if "ppo" in figures:
            print(f"SB3 PPO ({figures['ppo']['n_envs']} envs): {figures['ppo']['fps']:,.0f} fps")
        for where, b in figures.get("breakdown", {}).items():
            parts = ", ".join(f"{k} {v:.1f}" for k, v in b["us_per_part"].items())
            print(f"{where} (N = {b['n']}): {b['us_per_step']:.1f} µs per decision: {parts}")


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a few seconds: N = 1 and 16, tiny PPO, for CI")
    parser.add_argument("--seconds", type=float, default=None, help="length of each timed round")
    parser.add_argument("--rounds", type=int, default=None)
    parser.add_argument("--sizes", type=int, nargs="+", default=None, help=f"native N (default {SIZES})")
    parser.add_argument("--detectors", nargs="+", choices=tuple(DETECTORS), default=list(DETECTORS))
    parser.add_argument(
        "--only",
        nargs="+",
        choices=("single", "sync", "native", "ppo", "breakdown"),
        default=None,
        help="the parts to run (default: all but breakdown; --breakdown adds it)",
    )
    parser.add_argument("--breakdown", action="store_true", help="also the µs per part of a decision")
    parser.add_argument("--breakdown-n", type=int, default=1024)
    parser.add_argument("--sync-n", type=int, default=8)
    parser.add_argument("--ppo-envs", type=int, default=8)
    parser.add_argument("--ppo-steps", type=int, default=None)
    parser.add_argument(
        "--decision-batch-max-robots",
        type=int,
        default=None,
        help="envs of at most this many robots run a decision in one kernel and one detector call "
        "(default: leakgym.envs.core.DECISION_BATCH_MAX_ROBOTS); 0 runs every env step by step",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="folder of the JSON result (default benchmarks/results; with --quick, the system's temporary folder)",
    )
    args = parser.parse_args(argv)
    from leakgym.envs import core as env_core

    if args.decision_batch_max_robots is not None:  # the path switch, to compare both at one N
        env_core.DECISION_BATCH_MAX_ROBOTS = args.decision_batch_max_robots
    quick = args.quick
    seconds = args.seconds if args.seconds is not None else (0.05 if quick else 1.0)
    rounds = args.rounds if args.rounds is not None else (1 if quick else 3)
    sizes = tuple(args.sizes) if args.sizes else (QUICK_SIZES if quick else SIZES)
    ppo_steps = args.ppo_steps if args.ppo_steps is not None else (64 if quick else 20_000)
    parts = set(args.only or ("single", "sync", "native", "ppo"))
    if args.breakdown:
        parts.add("breakdown")
    decisions = 20 if quick else 500
    breakdown_n = min(args.breakdown_n, 16) if quick else args.breakdown_n

    results: dict = {
        "env_id": ENV_ID,
        "quick": quick,
        "seconds_per_round": seconds,
        "rounds": rounds,
        "decision_batch_max_robots": getattr(env_core, "DECISION_BATCH_MAX_ROBOTS", None),
        "detectors": {},
    }
    for name in args.detectors:
        spec = DETECTORS[name]
        figures: dict = {}
        if "single" in parts:
            figures["single"] = bench_single(spec, seconds, rounds)
        if "sync" in parts:
            figures["sync"] = bench_sync(spec, args.sync_n, seconds, rounds)
        if "native" in parts:
            figures["native"] = bench_native(spec, sizes, seconds, rounds)
        if "ppo" in parts:
            figures["ppo"] = bench_ppo(spec, args.ppo_envs, ppo_steps)
        if "breakdown" in parts:
            figures["breakdown"] = bench_breakdown(spec, breakdown_n, decisions)
        results["detectors"][name] = figures
    native = results["detectors"].get("matched_filter", {}).get("native", [])
    by_n = {row["n"]: row for row in native}
    if 4096 in by_n and 16384 in by_n:  # the flat-cost target: per-substep cost at 16384 over 4096
        results["substep_cost_16384_over_4096"] = (
            by_n[16384]["ns_per_robot_substep_kernel"] / by_n[4096]["ns_per_robot_substep_kernel"]
        )
    _print_summary(results)
    out = args.out if args.out is not None else (Path(tempfile.gettempdir()) if quick else None)
    path = write_result("bench_env_speed_quick" if quick else "bench_env_speed", results, directory=out)
    print(f"\nwrote {path}")
    if not all(math.isfinite(v) for v in _numbers(results)):
        raise SystemExit("a figure is not finite")
    return results


def _numbers(tree):
    if isinstance(tree, dict):
        for value in tree.values():
            yield from _numbers(value)
    elif isinstance(tree, list):
        for value in tree:
            yield from _numbers(value)
    elif isinstance(tree, float):
        yield tree


if __name__ == "__main__":
    main()
