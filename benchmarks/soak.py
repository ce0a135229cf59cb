"""Soak test of the environments: a long randomised rollout that must stay clean.

Run ``python benchmarks/soak.py`` (10^6 env-steps per target; ``--steps 20000`` for a
check in seconds). Four targets are driven with the same random schedule:

* the native ``PipeInspectionVectorEnv`` in each autoreset mode (``next_step``,
  ``same_step``, ``disabled``), and
* the SB3 adapter ``PipeInspectionSB3VecEnv``.

Every step's actions are uniform in [-1.5, 1.5] (outside the action space: clipped, as
documented); a fraction ``--invalid`` of the steps instead carry NaN, +inf or -inf for some
sub-environments, which the environment's contract says must raise ``ValueError`` and leave
the environment as it was (half the steps right after an episode end are such steps: the
autoreset is due then). Resets happen at random times (a random subset of sub-envs for
the native env, all of them for SB3, which has no partial reset; the finished ones for
``disabled``, which needs them).

Checked on every step: observations (also ``final_obs`` / ``terminal_observation``) finite
and inside the observation space, rewards finite, an invalid action refused with
``ValueError`` and nothing else. With ``--twin`` (default) a second environment with the
same seed takes only the valid calls, and its observations and rewards must equal the
first one's bit for bit: a refused step that changed any state would show there.

Reported per target: env-steps, refused steps, non-finite and out-of-space values, twin
mismatches, RSS at the start, after the first 10 % of the steps and at the end
(``/proc/self/status``; growth after the first 10 % would be a leak), and the throughput of the
soaked env's own calls (env-steps/s). The exit status is 1 if any check failed.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict, dataclass, field

import numpy as np


def rss_mib() -> float:
    with open("/proc/self/status", encoding="ascii") as handle:
        for line in handle:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


@dataclass
class Report:
    target: str
    env_steps: int = 0
    calls: int = 0
    refused: int = 0
    invalid_accepted: int = 0
    wrong_error: int = 0
    resets: int = 0
    episodes_finished: int = 0
    nonfinite_obs: int = 0
    outside_space: int = 0
    nonfinite_reward: int = 0
    twin_mismatches: int = 0
    first_problem: str = ""
    rss_start_mib: float = 0.0
    rss_warm_mib: float = float("nan")  # after the first 10 % of the steps (one-time allocations done)
    rss_end_mib: float = 0.0
    seconds: float = 0.0
    env_steps_per_s: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def failures(self) -> int:
        return (
            self.invalid_accepted
            + self.wrong_error
            + self.nonfinite_obs
            + self.outside_space
            + self.nonfinite_reward
            + self.twin_mismatches
        )

    def problem(self, text: str) -> None:
        if not self.first_problem:
            self.first_problem = f"call {self.calls}: {text}"


def check_obs(report: Report, obs: np.ndarray, low: np.ndarray, high: np.ndarray, what: str) -> None:
    obs = np.asarray(obs, dtype=np.float32)
    finite = np.isfinite(obs)
    if not finite.all():
        report.nonfinite_obs += int((~finite).sum())
        report.problem(f"non-finite {what}")
    outside = finite & ((obs < low) | (obs > high))
    if outside.any():
        report.outside_space += int(outside.sum())
        report.problem(
            f"{what} outside the observation space at features {sorted(set(np.nonzero(outside)[-1].tolist()))[:8]}"
        )


def step_invalid(env, actions, report) -> None:
    """Step ``env`` with NaN/inf ``actions``: the contract is a ValueError that changes nothing."""
    try:
        env.step(actions)
    except ValueError:
        report.refused += 1
    except Exception as exc:  # noqa: BLE001 - anything else breaks the contract
        report.wrong_error += 1
        report.problem(f"invalid action raised {type(exc).__name__}: {exc}")
    else:
        report.invalid_accepted += 1
        report.problem("an action with NaN/inf was accepted")


def invalid_actions(rng: np.random.Generator, actions: np.ndarray) -> np.ndarray:
    bad = actions.copy()
    rows = rng.random(bad.shape[0]) < 0.3
    rows[rng.integers(bad.shape[0])] = True
    bad[rows, 0] = rng.choice([np.nan, np.inf, -np.inf], int(rows.sum()))
    return bad


def soak_native(
    mode: str, steps: int, num_envs: int, seed: int, invalid: float, reset_rate: float, twin: bool, config, detector
) -> Report:
    from gymnasium.vector import AutoresetMode

    from leakgym.envs.vector import PipeInspectionVectorEnv

    autoreset = {
        "next_step": AutoresetMode.NEXT_STEP,
        "same_step": AutoresetMode.SAME_STEP,
        "disabled": AutoresetMode.DISABLED,
    }[mode]
    envs = [
        PipeInspectionVectorEnv(num_envs, config=config, detector=detector, autoreset_mode=autoreset)
        for _ in range(2 if twin else 1)
    ]
    report = Report(f"vector {mode}")
    space = envs[0].single_observation_space
    low, high = space.low, space.high
    schedule = np.random.default_rng(seed)
    obs = [env.reset(seed=seed)[0] for env in envs]
    check_obs(report, obs[0], low, high, "reset observation")
    needs_reset = np.zeros(num_envs, dtype=bool)
    just_done = False
    report.rss_start_mib = rss_mib()
    soaked = 0.0
    while report.env_steps < steps:
        report.calls += 1
        if mode == "disabled" and needs_reset.any() or schedule.random() < reset_rate:
            mask = needs_reset | (schedule.random(num_envs) < 0.25)
            if not mask.any():
                mask[schedule.integers(num_envs)] = True
            reseed = int(schedule.integers(0, 2**31)) if schedule.random() < 0.2 else None
            started = time.perf_counter()
            obs = [env.reset(seed=reseed, options={"reset_mask": mask})[0] for env in envs]
            soaked += time.perf_counter() - started
            needs_reset &= ~mask
            report.resets += 1
            check_obs(report, obs[0], low, high, "reset observation")
            continue
        actions = schedule.uniform(-1.5, 1.5, (num_envs, 1)).astype(np.float32)
        # Half the steps right after an episode end are invalid: the autoreset is due then.
        if schedule.random() < invalid or just_done and schedule.random() < 0.5:
            just_done = False
            step_invalid(envs[0], invalid_actions(schedule, actions), report)
            continue
        started = time.perf_counter()
        out = envs[0].step(actions)
        soaked += time.perf_counter() - started
        report.env_steps += num_envs
        if report.env_steps >= steps // 10 and report.rss_warm_mib != report.rss_warm_mib:
            report.rss_warm_mib = rss_mib()
        o, reward, terminated, truncated, infos = out
        check_obs(report, o, low, high, "observation")
        if not np.all(np.isfinite(reward)):
            report.nonfinite_reward += int((~np.isfinite(reward)).sum())
            report.problem("non-finite reward")
        done = terminated | truncated
        just_done = bool(done.any())
        report.episodes_finished += int(done.sum())
        if mode == "same_step" and done.any():
            for i in np.flatnonzero(done):
                check_obs(report, infos["final_obs"][i], low, high, "final_obs")
        if mode == "disabled":
            needs_reset |= done
        if twin:
            o2, reward2, *_ = envs[1].step(actions)
            if not (np.array_equal(o, o2) and np.array_equal(reward, reward2)):
                report.twin_mismatches += 1
                report.problem("the env that refused invalid actions differs from its twin")
                del envs[1:]  # one mismatch says it; stop comparing
                twin = False
    report.rss_end_mib = rss_mib()
    report.seconds = soaked
    report.env_steps_per_s = report.env_steps / soaked if soaked else float("nan")
    return report


def soak_sb3(
    steps: int, num_envs: int, seed: int, invalid: float, reset_rate: float, twin: bool, config, detector
) -> Report:
    from leakgym.sb3 import PipeInspectionSB3VecEnv

    envs = [
        PipeInspectionSB3VecEnv(num_envs, config=config, detector=detector, seed=seed) for _ in range(2 if twin else 1)
    ]
    report = Report("sb3 adapter")
    low, high = envs[0].observation_space.low, envs[0].observation_space.high
    schedule = np.random.default_rng(seed)
    obs = [env.reset() for env in envs]
    check_obs(report, obs[0], low, high, "reset observation")
    just_done = False
    report.rss_start_mib = rss_mib()
    soaked = 0.0
    while report.env_steps < steps:
        report.calls += 1
        if schedule.random() < reset_rate:
            reseed = int(schedule.integers(0, 2**31)) if schedule.random() < 0.2 else None
            started = time.perf_counter()
            for env in envs:
                if reseed is not None:
                    env.seed(reseed)
                obs = env.reset()
            soaked += time.perf_counter() - started
            report.resets += 1
            check_obs(report, obs, low, high, "reset observation")
            continue
        actions = schedule.uniform(-1.5, 1.5, (num_envs, 1)).astype(np.float32)
        if schedule.random() < invalid or just_done and schedule.random() < 0.5:
            just_done = False
            step_invalid(envs[0], invalid_actions(schedule, actions), report)
            continue
        started = time.perf_counter()
        o, reward, done, infos = envs[0].step(actions)
        soaked += time.perf_counter() - started
        report.env_steps += num_envs
        if report.env_steps >= steps // 10 and report.rss_warm_mib != report.rss_warm_mib:
            report.rss_warm_mib = rss_mib()
        check_obs(report, o, low, high, "observation")
        if not np.all(np.isfinite(reward)):
            report.nonfinite_reward += int((~np.isfinite(reward)).sum())
            report.problem("non-finite reward")
        report.episodes_finished += int(done.sum())
        just_done = bool(done.any())
        for i in np.flatnonzero(done):
            check_obs(report, infos[i]["terminal_observation"], low, high, "terminal_observation")
        if twin:
            o2, reward2, *_ = envs[1].step(actions)
            if not (np.array_equal(o, o2) and np.array_equal(reward, reward2)):
                report.twin_mismatches += 1
                report.problem("the env that refused invalid actions differs from its twin")
                del envs[1:]
                twin = False
    report.rss_end_mib = rss_mib()
    report.seconds = soaked
    report.env_steps_per_s = report.env_steps / soaked if soaked else float("nan")
    return report


TARGETS = ("next_step", "same_step", "disabled", "sb3")
# Short sections, as configs/policy/tiny.yaml: episodes of at most 400 steps.
SHORT = dict(
    scenario={"section_length": 4.0, "joint_spacing": 2.0, "start_margin": 0.5, "min_feature_gap": 0.3},
    episode={"max_time_s": 8.0},
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--steps", type=int, default=1_000_000, help="env-steps per target (default 10^6)")
    parser.add_argument("--num-envs", type=int, default=64, help="sub-environments (default 64)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--invalid", type=float, default=0.05, help="fraction of steps with NaN/inf actions")
    parser.add_argument("--reset-rate", type=float, default=0.002, help="chance of a random reset per call")
    parser.add_argument("--targets", default=",".join(TARGETS), help=f"comma-separated subset of {TARGETS}")
    parser.add_argument("--version", default="v0", help="environment version (v0, v1, v2)")
    parser.add_argument(
        "--full-sections",
        action="store_true",
        help="the version's own pipe sections (long episodes); default: 4 m sections and 8 s "
        "episodes, so that episodes end (and autoreset runs) every few hundred steps",
    )
    parser.add_argument("--no-twin", action="store_true", help="skip the twin comparison (twice as fast)")
    parser.add_argument("--json", default=None, help="also write the reports to this JSON file")
    parser.add_argument("--quick", action="store_true", help="a smoke run: 2000 env-steps per target on 8 sub-envs")
    args = parser.parse_args(argv)
    if args.quick:
        args.steps, args.num_envs = 2_000, 8
    if args.steps < 1 or args.num_envs < 1:
        parser.error("--steps and --num-envs must be positive")

    from leakgym.detectors.factory import make_detector
    from leakgym.envs.config import build_config

    config = build_config(None, version=args.version, **({} if args.full_sections else SHORT))
    started = time.perf_counter()
    detector = make_detector(None, config.simulator)  # the default detector, calibrated once, shared
    print(
        f"default detector ready in {time.perf_counter() - started:.1f} s; {args.steps} env-steps per target, "
        f"{args.num_envs} sub-envs, {args.invalid:.0%} invalid steps, version {args.version}"
        f"{'' if args.full_sections else ' (short sections)'}, "
        f"load average {os.getloadavg()[0]:.2f}",
        flush=True,
    )
    reports = []
    for target in [t for t in args.targets.split(",") if t]:
        if target not in TARGETS:
            parser.error(f"unknown target {target!r}; valid: {TARGETS}")
        common = (
            args.steps,
            args.num_envs,
            args.seed,
            args.invalid,
            args.reset_rate,
            not args.no_twin,
            config,
            detector,
        )
        report = soak_sb3(*common) if target == "sb3" else soak_native(target, *common)
        reports.append(report)
        print(
            f"{report.target:18s} {report.env_steps:>9d} env-steps  refused {report.refused:>5d}  "
            f"resets {report.resets:>4d}  episodes {report.episodes_finished:>6d}  "
            f"non-finite {report.nonfinite_obs + report.nonfinite_reward}  outside space {report.outside_space}  "
            f"twin mismatches {report.twin_mismatches}  RSS {report.rss_start_mib:.0f} -> "
            f"{report.rss_warm_mib:.0f} (10 %) -> {report.rss_end_mib:.0f} MiB  "
            f"{report.env_steps_per_s:,.0f} env-steps/s"
            + (f"\n  FAILED: {report.first_problem}" if report.failures else ""),
            flush=True,
        )
    print(f"load average {os.getloadavg()[0]:.2f}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump({"args": vars(args), "reports": [asdict(r) for r in reports]}, handle, indent=2)
    failed = [r.target for r in reports if r.failures]
    print("all checks passed" if not failed else f"checks FAILED: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
