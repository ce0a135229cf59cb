"""One simulated inspection pass at constant speed: detections against ground truth, and a plot.

``python train.py inspect`` drives ``PipeInspection-vN`` (the latest version unless
``--version`` says otherwise) at a fixed speed command with the built-in matched-filter
detector (or any detector spec: ``pretrained`` is the shipped LeakNet), prints every alarm
next to the true leaks, and writes a figure of both force traces along the pipe with leaks,
joints, deposits and alarms marked.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .detectors.factory import DETECTOR_NAMES
from .envs.config import ENV_VERSIONS, LATEST_VERSION, build_config
from .envs.pipe_inspection import PipeInspectionEnv
from .envs.registry import env_id_for_version
from .figures import new_figure, save_png
from .physics import contact
from .progname import program_name

# The default demonstration section holds a leak at least this wide: from 2 mm both detectors
# find most leaks at the default speed (the detector leaderboard, docs/benchmarks.md).
DEMO_LEAK_MM = 2.0


@dataclass
class InspectionRecord:
    """Everything recorded along one pass (per-sample traces and per-alarm rows)."""

    position: np.ndarray  # (T,) m
    forces: np.ndarray  # (T, 2) N
    alarms: list[dict]
    leaks: np.ndarray  # scenario leak rows
    joints: np.ndarray
    deposits: np.ndarray
    final_info: dict
    threshold: float


def run_inspection(
    speed_command: float = 0.5, seed: int = 0, detector=None, config=None, **sections
) -> InspectionRecord:
    """Drive one episode at a constant normalised ``speed_command`` and record it."""
    if not -1.0 <= speed_command <= 1.0 or speed_command == 0.0:
        raise ValueError(f"speed_command must be in [-1, 1] and non-zero, got {speed_command!r}")
    env = PipeInspectionEnv(config=config, detector=detector, **sections)
    env.reset(seed=seed)
    core = env.core
    scenario = core.sim.scenarios[0]
    positions, forces, alarms = [], [], []
    action = np.array([speed_command], dtype=np.float32)
    samples = env.config.timing.samples_per_control_step
    while True:
        _, _, terminated, truncated, info = env.step(action)
        positions.append(core.positions[0, -samples:].copy())
        forces.append(core.forces[0, -samples:].copy())
        if info["alarm"]:
            alarms.append(
                {
                    k: info[k]
                    for k in ("time", "alarm_position", "alarm_phi", "alarm_size", "alarm_matched", "alarm_phi_error")
                }
            )
        if terminated or truncated:
            break
    features = scenario.features
    kinds = features[:, contact.COL_KIND]
    return InspectionRecord(
        position=np.concatenate(positions),
        forces=np.concatenate(forces),
        alarms=alarms,
        leaks=scenario.leaks,
        joints=scenario.joint_positions.copy(),
        deposits=features[kinds == contact.FEATURE_DEPOSIT],
        final_info=info,
        threshold=float(env.detector.threshold),
    )


def first_seed_with_leaks(seed: int, config=None, limit: int = 100, min_diameter_mm: float = 0.0, **sections) -> int:
    """The first scenario seed from ``seed`` on whose section holds at least one leak of at
    least ``min_diameter_mm`` (a demonstration should show detections; about one section in
    four has no leak, and leaks under about 1.5 mm are near the detectors' floor)."""

    if not (math.isfinite(min_diameter_mm) and min_diameter_mm >= 0.0):
        raise ValueError(f"min_diameter_mm must be finite and >= 0, got {min_diameter_mm!r}")
    params = build_config(config, **sections).simulator
    for candidate in range(seed, seed + limit):
        leaks = params.sample_scenario(np.random.default_rng(candidate)).leaks
        if leaks.shape[0] and leaks[:, contact.COL_SIZE].max() * 1e3 >= min_diameter_mm:
            return candidate
    raise ValueError(f"no section with a leak of {min_diameter_mm:g} mm or more among seeds {seed}..{seed + limit - 1}")


def detection_table(record: InspectionRecord, tolerance: float) -> str:
    """Text table: each true leak with the alarm that found it, then the false alarms."""
    lines = [
        "true leaks:",
        f"  {'position m':>10} {'phi deg':>8} {'d mm':>6} {'found by alarm at':>18} {'phi est':>8} {'phi err':>8}",
    ]
    used = set()
    for leak in record.leaks:
        x, phi = leak[contact.COL_POSITION], leak[contact.COL_PHI]
        match = None
        for k, alarm in enumerate(record.alarms):
            if k not in used and alarm["alarm_matched"] and abs(alarm["alarm_position"] - x) <= tolerance:
                match = k
                break
        if match is None:
            lines.append(f"  {x:10.2f} {math.degrees(phi):8.1f} {leak[contact.COL_SIZE] * 1e3:6.2f} {'MISSED':>18}")
            continue
        used.add(match)
        a = record.alarms[match]
        lines.append(
            f"  {x:10.2f} {math.degrees(phi):8.1f} {leak[contact.COL_SIZE] * 1e3:6.2f} "
            f"{a['alarm_position']:18.2f} {math.degrees(a['alarm_phi']):8.1f} "
            f"{math.degrees(a['alarm_phi_error']):8.1f}"
        )
    if not len(record.leaks):
        lines.append("  (none in this section)")
    others = [a for k, a in enumerate(record.alarms) if k not in used]
    lines.append(f"other alarms ({len(others)}):")
    for a in others:
        cause = "re-check of a found leak" if a["alarm_matched"] else "FALSE ALARM"
        nearest = _nearest_feature(record, a["alarm_position"])
        lines.append(
            f"  at {a['alarm_position']:7.2f} m, phi est {math.degrees(a['alarm_phi']):6.1f} deg: {cause}{nearest}"
        )
    return "\n".join(lines)


def _nearest_feature(record: InspectionRecord, position: float) -> str:
    candidates = [(abs(j - position), "joint", j) for j in record.joints]
    candidates += [
        (abs(d[contact.COL_POSITION] - position), "deposit", d[contact.COL_POSITION]) for d in record.deposits
    ]
    if not candidates:
        return ""
    distance, kind, where = min(candidates)
    return f" (nearest confounder: {kind} at {where:.2f} m)" if distance < 0.5 else ""


def plot_inspection(record: InspectionRecord, path: str | Path, title: str = "") -> Path:
    """Write the force traces along the pipe with leaks, joints, deposits and alarms marked:
    the whole section on top, and a zoom of +-0.4 m around each leak below it."""
    leaks = record.leaks[:4]
    fig = new_figure(13, 7.5 if len(leaks) else 5, dpi=100)
    grid = fig.add_gridspec(2 if len(leaks) else 1, max(len(leaks), 1), height_ratios=(1.3, 1)[: 1 + bool(len(leaks))])
    ax = fig.add_subplot(grid[0, :])
    _draw_pass(ax, record, None)
    ax.set_title(title)
    ax.legend(loc="lower right", fontsize=8, ncol=4)
    for k, leak in enumerate(leaks):
        zoom = fig.add_subplot(grid[1, k])
        x = leak[contact.COL_POSITION]
        _draw_pass(zoom, record, (x - 0.4, x + 0.4))
        zoom.set_title(
            f"leak at {x:.2f} m: {leak[contact.COL_SIZE] * 1e3:.1f} mm, "
            f"phi {math.degrees(leak[contact.COL_PHI]):.0f} deg",
            fontsize=9,
        )
    fig.tight_layout()
    path = Path(path)
    save_png(fig, path)
    return path


def _draw_pass(ax, record: InspectionRecord, window: tuple[float, float] | None) -> None:
    keep = slice(None) if window is None else (record.position >= window[0]) & (record.position <= window[1])
    position, forces = record.position[keep], record.forces[keep]
    ax.plot(position, forces[:, 0], "k--", linewidth=0.7, label="y1 (sensor A)")
    ax.plot(position, forces[:, 1], "r-", linewidth=0.7, label="y2 (sensor B)")
    top = float(np.abs(forces).max()) * 1.2 if forces.size else 1.0
    for j in record.joints:
        ax.axvline(j, color="0.6", linewidth=1.0, linestyle=":")
    for d in record.deposits:
        ax.axvspan(d[contact.COL_POSITION] - 0.03, d[contact.COL_POSITION] + 0.03, color="tab:brown", alpha=0.3)
    for leak in record.leaks:
        ax.axvspan(leak[contact.COL_POSITION] - 0.05, leak[contact.COL_POSITION] + 0.05, color="tab:blue", alpha=0.25)
    for a in record.alarms:
        marker, colour = ("v", "tab:green") if a["alarm_matched"] else ("x", "tab:red")
        ax.plot([a["alarm_position"]], [top * 0.8], marker, color=colour, markersize=9)
    if window is None:
        ax.plot([], [], "v", color="tab:green", label="alarm (true leak)")
        ax.plot([], [], "x", color="tab:red", label="alarm (false)")
        ax.plot([], [], color="tab:blue", alpha=0.4, linewidth=8, label="leak")
        ax.plot([], [], color="tab:brown", alpha=0.4, linewidth=8, label="deposit")
        ax.plot([], [], color="0.6", linestyle=":", label="joint")
        ax.set_ylabel("sensor force (N)")
    else:
        ax.set_xlim(*window)
    ax.set_xlabel("position along the pipe (m)")
    ax.set_ylim(-top, top)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog=program_name("inspect"),
        description="Simulate one inspection pass at constant speed with a detector in the loop; "
        "print detections against the ground truth and write a figure of the traces.",
    )
    parser.add_argument(
        "--speed",
        type=float,
        default=0.4,
        help="normalised speed command in [-1, 1] (x 1.3 m/s); default 0.4 (0.52 m/s)",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=None,
        help="scenario seed (default: the first seed from 0 whose section holds a leak of --min-leak-mm or more)",
    )
    parser.add_argument(
        "--min-leak-mm",
        type=float,
        default=DEMO_LEAK_MM,
        help=f"without --seed, the smallest leak diameter the chosen section must hold "
        f"(default {DEMO_LEAK_MM:g} mm, where both detectors find most leaks; 0: any leak)",
    )
    parser.add_argument(
        "--version",
        default=LATEST_VERSION,
        choices=ENV_VERSIONS,
        help=f"environment version whose settings the pass uses (default {LATEST_VERSION})",
    )
    parser.add_argument("--config", default=None, help="environment YAML merged over the version's settings")
    parser.add_argument(
        "--detector",
        default=None,
        help=f"a detector name {', '.join(DETECTOR_NAMES)} (default matched_filter; "
        "pretrained is the shipped LeakNet) or a classifier checkpoint .pt",
    )
    parser.add_argument("--out", default="out/inspection.png", help="figure path (default out/inspection.png)")
    args = parser.parse_args(argv)
    env_cfg = build_config(args.config, version=args.version)
    seed = first_seed_with_leaks(0, env_cfg, min_diameter_mm=args.min_leak_mm) if args.seed is None else args.seed
    record = run_inspection(args.speed, seed, detector=args.detector, config=env_cfg)
    info = record.final_info
    v = args.speed * env_cfg.robot.max_speed
    print(
        f"Inspection of a {env_cfg.scenario.section_length:g} m section at {v:.2f} m/s "
        f"({env_id_for_version(args.version)}, seed {seed}), detector threshold {record.threshold:.3g}"
    )
    print(detection_table(record, env_cfg.episode.match_tolerance))
    print(
        f"found {info['leaks_found']}/{info['leaks_total']} leaks, {info['false_alarms']} false alarms, "
        f"mission time {info['time']:.1f} s, return {info['episode_return']:.2f}"
    )
    path = plot_inspection(record, args.out, f"constant speed {v:.2f} m/s, seed {seed}")
    print(f"figure: {path}")
    return 0
