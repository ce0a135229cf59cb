"""Benchmark: are the detectors robust to the speeds a speed policy drives?

Runs whole inspection episodes (``agents.speed.rollout.run_episodes``) with a constant speed
and with the heuristic policy, each as it is and under four perturbations of its command, for
the matched filter and for LeakNet checkpoints, and prints recall and false alarms per km,
with the verdict of the detector's robustness target: under each perturbation recall falls
by at most 0.05 and false alarms per km rise by at most 1.5x against the same policy and
detector unperturbed.

Perturbations (normalised commands, ``v = command x v_max``; phases random per robot):

* ``jitter``: ``+ N(0, 0.1)`` redrawn every 5 control steps (0.1 s), exploration noise;
* ``accelerate``: ``+0.3`` and ``-0.3`` alternately, 1 s each: each swing of 0.78 m/s runs
  the drive at its acceleration limit (``a_max tau`` = 0.3 m/s with the defaults) for 0.3 s;
* ``stop``: command 0 for 0.3 s every 2 s;
* ``reversal``: the command negated for 0.3 s every 3 s (back up, then pass again).

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_detector_speed_robustness.py \\
        --checkpoint runs/default/best.pt --matched-filter --sections 100

``--plot F.png`` draws the recall by passing speed and where each run passes its leaks.

Speed-matched reference (``--speed-matched``): a perturbation changes the speeds at which the
leaks are passed as well as adding accelerations (``accelerate`` on the constant policy
cruises alternately at 1.04 and 0.26 m/s, and 80 % of the leaks are passed at the fast
speed), and recall falls with the passing speed for any detector. To separate the two, the
benchmark records the speed at which each leak is first passed and, from unperturbed
constant-speed runs over ``--reference-speeds``, the recall ``r(v)`` of leaks passed at ``v``
(bins of 0.1 m/s). The speed-matched recall of a run is the mean of ``r(v_i)`` over its
leaks ``i``: what the detector finds, unperturbed, at the same passing speeds. Its excess
over the recall measured is the part of the drop that the accelerations, stops and
reversals themselves cause (column ``d matched``; verdict ``matched``).

Figures depend only on the seeds, not on the machine (the rollout is deterministic); the
wall time and load are printed. The column ``FA`` is the count of false alarms behind the
rate: a ratio of a few counts is dominated by Poisson noise, so use enough sections.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

PERTURBATIONS = ("none", "jitter", "accelerate", "stop", "reversal")


class Perturbed:
    """A policy whose commands are perturbed (see the module docstring); SB3's ``predict``."""

    def __init__(self, base, kind: str, seed: int = 0, control_period_s: float = 0.02) -> None:
        if kind not in PERTURBATIONS:
            raise ValueError(f"perturbation {kind!r} is unknown; valid: {PERTURBATIONS}")
        self.base, self.kind = base, kind
        self.rng = np.random.default_rng(seed)
        self.steps_per_s = int(round(1.0 / control_period_s))
        self.count = None

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        action, _ = self.base.predict(obs, episode_start=episode_start, deterministic=deterministic)
        action = np.asarray(action, dtype=np.float64).reshape(-1, 1)
        n = action.shape[0]
        if self.count is None:
            self.count = self.rng.integers(0, 10 * self.steps_per_s, n)  # random phases
            self.jitter = np.zeros((n, 1))
        k, sps = self.count, self.steps_per_s
        if self.kind == "jitter":
            due = k % 5 == 0
            self.jitter[due] = self.rng.normal(0.0, 0.1, (int(due.sum()), 1))
            action = action + self.jitter
        elif self.kind == "accelerate":
            action = action + np.where((k // sps) % 2 == 0, 0.3, -0.3)[:, None]
        elif self.kind == "stop":
            action = np.where((k % (2 * sps) < int(0.3 * sps))[:, None], 0.0, action)
        elif self.kind == "reversal":
            action = np.where((k % (3 * sps) < int(0.3 * sps))[:, None], -action, action)
        self.count = k + 1
        return np.clip(action, -1.0, 1.0).astype(np.float32), None


SPEED_BIN_M_S = 0.1  # bins of the passing speed in the speed-matched reference


class PassRecorder:
    """Wraps a policy and records, for every leak, ``|v|`` when the robot first passes it.

    ``run_episodes`` hands the core to ``attach``; each ``predict`` then sees the robots'
    positions after the last step, and a leak between the previous and the current position
    is passed at the current speed (decisions are 60 ms apart: a few cm of travel)."""

    def __init__(self, base) -> None:
        self.base, self.core, self.previous = base, None, None

    def attach(self, core) -> None:
        self.core = core
        if hasattr(self.base, "attach"):
            self.base.attach(core)
        st = core.state
        self.pass_speed = np.full(st.leak_position.shape, np.nan)
        self.previous = st.positions[:, -1].copy()

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        st = self.core.state
        position, speed = st.positions[:, -1], np.abs(st.speeds[:, -1])
        lo, hi = np.minimum(self.previous, position), np.maximum(self.previous, position)
        leaks = st.leak_position
        crossed = np.isnan(self.pass_speed) & (leaks >= lo[:, None]) & (leaks <= hi[:, None]) & (hi > lo)[:, None]
        self.pass_speed = np.where(crossed, speed[:, None], self.pass_speed)
        self.previous = position.copy()
        return self.base.predict(obs, episode_start=episode_start, deterministic=deterministic)

    def passes(self) -> tuple[np.ndarray, np.ndarray]:
        """``(speed, found)`` of every leak of the episodes (speed NaN: never passed)."""
        st = self.core.state
        present = np.arange(st.leak_position.shape[1])[None, :] < st.leak_count[:, None]
        return self.pass_speed[present], st.leak_found[present]


def recall_by_speed(speed: np.ndarray, found: np.ndarray, bins: int) -> tuple[np.ndarray, np.ndarray]:
    """Per passing-speed bin of SPEED_BIN_M_S: (leaks, recall) (NaN where a bin is empty)."""
    index = np.clip((speed[np.isfinite(speed)] / SPEED_BIN_M_S).astype(int), 0, bins - 1)
    counts = np.bincount(index, minlength=bins)
    hits = np.bincount(index, weights=found[np.isfinite(speed)].astype(float), minlength=bins)
    return counts, np.where(counts > 0, hits / np.maximum(counts, 1), np.nan)


def speed_matched_recall(speed: np.ndarray, reference: np.ndarray) -> float:
    """Mean of the reference recall at each leak's passing speed (0 for leaks never passed),
    interpolated linearly between the centres of the bins the reference visited."""
    visited = np.flatnonzero(np.isfinite(reference))
    at = np.interp(np.nan_to_num(speed, nan=0.0), (visited + 0.5) * SPEED_BIN_M_S, reference[visited])
    return float(np.where(np.isfinite(speed), at, 0.0).sum() / max(speed.size, 1))


def measure(config, detector, policy_name: str, kind: str, seeds, command: float = 0.5) -> dict:
    from leakgym_agents.speed.baselines import ConstantSpeedPolicy, HeuristicPolicy
    from leakgym_agents.speed.rollout import run_episodes

    vmax = config.simulator.robot.max_speed
    base = HeuristicPolicy(config) if policy_name == "heuristic" else ConstantSpeedPolicy(command, vmax)
    policy = (
        base
        if kind == "none"
        else Perturbed(base, kind, seed=int(seeds[0]), control_period_s=config.simulator.timing.control_period_s)
    )
    recorder = PassRecorder(policy)
    results, _ = run_episodes(config, detector, recorder, seeds)
    km = results.distance.sum() / 1000.0
    pass_speed, found = recorder.passes()
    return {
        "recall": float(results.leaks_found.sum() / max(results.leaks_total.sum(), 1)),
        "false_alarms": int(results.false_alarms.sum()),
        "km": float(km),
        "false_alarms_per_km": float(results.false_alarms.sum() / max(km, 1e-9)),
        "speed": float(results.distance.sum() / results.mission_time.sum()),
        "_passes": (pass_speed, found),
    }


def speed_bins(config) -> int:
    """Bins of SPEED_BIN_M_S up to the drive's top speed, and one past it."""
    return int(np.ceil(config.simulator.robot.max_speed / SPEED_BIN_M_S)) + 1


def reference_recall(config, detector, seeds, commands) -> dict:
    """Recall by passing speed of unperturbed constant-speed runs at ``commands`` (pooled)."""
    bins = speed_bins(config)
    speeds, found = [], []
    for command in commands:
        m = measure(config, detector, "constant", "none", seeds, command=command)
        speeds.append(m["_passes"][0])
        found.append(m["_passes"][1])
    counts, recall = recall_by_speed(np.concatenate(speeds), np.concatenate(found), bins)
    return {
        "bin_m_s": SPEED_BIN_M_S,
        "commands": list(commands),
        "leaks": counts.tolist(),
        "recall": recall.tolist(),
        "_recall": recall,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", action="append", default=[], help="LeakNet best.pt (repeatable)")
    parser.add_argument("--matched-filter", action="store_true", help="also the matched filter")
    parser.add_argument("--sections", type=int, default=100, help="episodes (seeds from --seed)")
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--policies", default="constant,heuristic")
    parser.add_argument("--perturbations", default=",".join(PERTURBATIONS))
    parser.add_argument("--env-version", default="v0")
    parser.add_argument("--json", default=None, help="also write the figures here")
    parser.add_argument(
        "--speed-matched",
        action="store_true",
        help="also the speed-matched reference (module docstring): more constant-speed runs",
    )
    parser.add_argument(
        "--plot",
        default=None,
        help="also draw recall by passing speed (with --speed-matched) and where each run passes its leaks, as a PNG",
    )
    parser.add_argument(
        "--reference-speeds",
        default="0.1,0.2,0.35,0.5,0.65,0.8,1.0",
        help="normalised commands of the reference's constant-speed runs",
    )
    parser.add_argument(
        "--replot", default=None, metavar="JSON", help="only draw --plot from a --json this benchmark wrote earlier"
    )
    args = parser.parse_args(argv)
    if args.replot:
        if not args.plot:
            parser.error("--replot needs --plot")
        with open(args.replot) as handle:
            print(f"figure: {plot_passing_speeds(json.load(handle), args.plot)}")
        return 0
    import torch

    from leakgym.detectors.factory import make_detector
    from leakgym.envs.config import build_config

    torch.set_num_threads(1)
    config = build_config(version=args.env_version)
    seeds = np.arange(args.seed, args.seed + args.sections)
    detectors = {}
    if args.matched_filter:
        detectors["matched filter"] = None
    for path in args.checkpoint:
        detectors[os.path.basename(os.path.dirname(os.path.abspath(path))) or path] = path
    kinds = [k for k in args.perturbations.split(",") if k]
    if "none" not in kinds:
        kinds.insert(0, "none")
    started = time.perf_counter()
    out: dict = {
        "load_average": os.getloadavg(),
        "sections": args.sections,
        "seed": args.seed,
        "env_version": args.env_version,
        "results": {},
    }
    print(
        f"{args.sections} sections from seed {args.seed}, {args.env_version}; load average "
        f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}"
    )
    print(
        f"{'detector':18s} {'policy':10s} {'perturbation':11s} {'recall':>7s} {'FA/km':>8s} {'FA':>5s} {'speed':>6s}"
        f" {'d recall':>9s} {'FA ratio':>8s}  verdict"
        + (f" {'matched':>8s} {'d matched':>9s}  verdict" if args.speed_matched else "")
    )
    all_met = True
    bins = speed_bins(config)
    for det_name, spec in detectors.items():
        detector = make_detector(spec, config.simulator)
        reference = None
        if args.speed_matched:
            commands = [float(x) for x in args.reference_speeds.split(",") if x]
            reference = reference_recall(config, detector, seeds, commands)
            out.setdefault("reference", {})[det_name] = {k: v for k, v in reference.items() if not k.startswith("_")}
            print(
                f"{det_name}: recall by passing speed ({SPEED_BIN_M_S} m/s bins) "
                + " ".join(f"{r:.2f}" if np.isfinite(r) else "-" for r in reference["_recall"]),
                flush=True,
            )
        for policy in [p for p in args.policies.split(",") if p]:
            ref = None
            for kind in kinds:
                m = measure(config, detector, policy, kind, seeds)
                out["results"].setdefault(det_name, {}).setdefault(policy, {})[kind] = m
                if kind == "none":
                    ref, tail = m, ""
                else:
                    drop = ref["recall"] - m["recall"]
                    ratio = m["false_alarms_per_km"] / max(ref["false_alarms_per_km"], 1e-9)
                    # No false alarms either way is no rise; with none unperturbed, one per
                    # section's km or less is within the noise of a 1.5x ratio.
                    if ref["false_alarms"] == 0:
                        ratio = 1.0 if m["false_alarms"] == 0 else float("inf")
                    ok = drop <= 0.05 and ratio <= 1.5
                    all_met &= ok
                    m.update(recall_drop=drop, false_alarm_ratio=ratio, met=ok)
                    tail = f" {drop:+9.3f} {ratio:8.2f}  {'met' if ok else 'NOT met'}"
                if reference is not None:
                    matched = speed_matched_recall(m["_passes"][0], reference["_recall"])
                    m["speed_matched_recall"] = matched
                    if kind != "none":
                        excess = matched - m["recall"]
                        ok_matched = excess <= 0.05 and m["false_alarm_ratio"] <= 1.5
                        m.update(speed_matched_drop=excess, speed_matched_met=ok_matched)
                        tail += f" {matched:8.3f} {excess:+9.3f}  {'met' if ok_matched else 'NOT met'}"
                    else:
                        tail += f"{'':>14s} {matched:8.3f}"
                counts, by_speed = recall_by_speed(*m.pop("_passes"), bins)
                m["passes_by_speed"] = {"bin_m_s": SPEED_BIN_M_S, "leaks": counts.tolist(), "recall": by_speed.tolist()}
                print(
                    f"{det_name:18s} {policy:10s} {kind:11s} {m['recall']:7.3f} {m['false_alarms_per_km']:8.1f} "
                    f"{m['false_alarms']:5d} {m['speed']:6.3f}{tail}",
                    flush=True,
                )
    out["wall_s"] = time.perf_counter() - started
    out["load_average_end"] = os.getloadavg()
    print(f"wall {out['wall_s']:.0f} s; load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(out, handle, indent=1)
    if args.plot:
        print(f"figure: {plot_passing_speeds(out, args.plot)}")
    return 0 if all_met else 1


def plot_passing_speeds(out: dict, path: str) -> str:
    """Top: each detector's recall by passing speed on unperturbed constant-speed runs (the
    speed-matched reference, where measured). Bottom: the share of each run's leaks first
    passed in each speed bin, per policy and perturbation (first detector's runs)."""
    from leakgym.figures import new_figure, save_png

    fig = new_figure(7.0, 6.0, dpi=120)
    top, bottom = fig.subplots(2, 1, sharex=True)
    for det_name, ref in out.get("reference", {}).items():
        recall = np.asarray(ref["recall"], dtype=float)
        centre = (np.arange(recall.size) + 0.5) * ref["bin_m_s"]
        ok = np.isfinite(recall)
        top.plot(centre[ok], recall[ok], "o-", label=det_name)
    top.set_ylabel("recall (unperturbed, constant speed)")
    top.set_ylim(0, 1)
    top.grid(alpha=0.3)
    if out.get("reference"):
        top.legend(fontsize=8)
    first_name = next(iter(out["results"]), "")
    first = out["results"].get(first_name, {})
    runs = [(policy, kind, m) for policy, by_kind in first.items() for kind, m in by_kind.items()]
    width = SPEED_BIN_M_S / max(len(runs), 1)
    for i, (policy, kind, m) in enumerate(runs):
        leaks = np.asarray(m["passes_by_speed"]["leaks"], dtype=float)
        share = leaks / max(leaks.sum(), 1.0)
        left = np.arange(leaks.size) * SPEED_BIN_M_S + i * width
        bottom.bar(left, share, width=width, align="edge", label=f"{policy}, {kind}: recall {m['recall']:.3f}")
    bottom.set_xlabel("speed when the leak is first passed, m/s")
    bottom.set_ylabel("share of the run's leaks")
    bottom.grid(alpha=0.3)
    bottom.legend(fontsize=7, title=f"runs with the {first_name}", title_fontsize=7)
    fig.suptitle(f"{out['env_version']}, {out['sections']} sections from seed {out['seed']}", fontsize=9)
    fig.tight_layout()
    return str(save_png(fig, path))


if __name__ == "__main__":
    raise SystemExit(main())
