"""The example-episode figure: position, speed, forces and detector score of one traced episode."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from leakgym.figures import new_figure, save_png

from .rollout import EpisodeTrace


def reversal_steps(speed: np.ndarray, dead_band: float = 0.02) -> np.ndarray:
    """Steps where the direction of travel changes, with a dead band (m/s) so that jitter
    around standstill is not counted."""
    direction = 0
    out = []
    for k, v in enumerate(speed):
        new = 1 if v > dead_band else (-1 if v < -dead_band else direction)
        if direction and new != direction:
            out.append(k)
        direction = new
    return np.asarray(out, dtype=np.int64)


def episode_figure(trace: EpisodeTrace, name: str, seed: int, path: Path) -> None:
    """Position, speed, force and detector traces of one episode, with the leaks, joints,
    alarms (found / false) and reversals marked."""
    a = trace.arrays()
    t = a["time"]
    fig = new_figure(8.0, 11.0, dpi=110)
    grid = fig.add_gridspec(5, 1, height_ratios=(2.0, 2.0, 1.2, 1.5, 1.0))
    map_ax = fig.add_subplot(grid[0])
    pos_ax = fig.add_subplot(grid[1])
    speed_ax, force_ax, score_ax = (fig.add_subplot(grid[i], sharex=pos_ax) for i in (2, 3, 4))
    axes = [map_ax, pos_ax, speed_ax, force_ax, score_ax]
    # Speed against position: what the policy does where (joints, leaks, alarms, reversals).
    map_ax.plot(a["position"], a["speed"], color="tab:blue", linewidth=1.0, label="speed")
    for j in trace.joints:
        map_ax.axvline(j, color="0.6", linestyle=":", linewidth=1)
    for x, found in zip(trace.leak_position, trace.leak_found):
        map_ax.axvline(x, color="tab:green" if found else "tab:red", linewidth=1.4, alpha=0.8)
    if a["alarm_time"].size:
        at_speed = np.interp(a["alarm_time"], t, a["speed"])
        m = a["alarm_matched"]
        map_ax.plot(a["alarm_position"][m], at_speed[m], "^", color="tab:green", markersize=8, label="alarm at a leak")
        map_ax.plot(a["alarm_position"][~m], at_speed[~m], "x", color="tab:red", markersize=8, label="false alarm")
    turns = reversal_steps(a["speed"])
    if turns.size:
        map_ax.plot(a["position"][turns], a["speed"][turns], "o", mfc="none", color="k", markersize=7, label="reversal")
    map_ax.axhline(0.0, color="0.5", linewidth=0.8)
    map_ax.plot([], [], color="tab:green", label="leak (found)")
    map_ax.plot([], [], color="tab:red", label="leak (missed)")
    map_ax.plot([], [], color="0.6", linestyle=":", label="joint")
    map_ax.set_xlabel("position along the section (m)")
    map_ax.set_ylabel("speed (m/s)")
    map_ax.set_xlim(0.0, trace.section_length)
    map_ax.legend(loc="lower right", fontsize=7, ncol=3)
    map_ax.set_title(f"{name}: episode seed {seed}, speed against position", fontsize=10)
    pos_ax.plot(t, a["position"], color="tab:blue", label="position")
    for j in trace.joints:
        pos_ax.axhline(j, color="0.6", linestyle=":", linewidth=1)
    for x, found in zip(trace.leak_position, trace.leak_found):
        pos_ax.axhline(x, color="tab:green" if found else "tab:red", linewidth=1.2, alpha=0.8)
    matched = a["alarm_matched"]
    if matched.size:
        pos_ax.plot(
            a["alarm_time"][matched],
            a["alarm_position"][matched],
            "^",
            color="tab:green",
            markersize=8,
            label="alarm (leak found or re-check)",
        )
        pos_ax.plot(
            a["alarm_time"][~matched],
            a["alarm_position"][~matched],
            "x",
            color="tab:red",
            markersize=8,
            label="false alarm",
        )
    flips = reversal_steps(a["speed"])
    if flips.size:
        pos_ax.plot(t[flips], a["position"][flips], "o", mfc="none", color="k", markersize=7, label="reversal")
        for ax in (speed_ax, force_ax):
            for k in flips:
                ax.axvline(t[k], color="k", linewidth=0.6, alpha=0.4)
    pos_ax.plot([], [], color="tab:green", label="leak (found)")
    pos_ax.plot([], [], color="tab:red", label="leak (missed)")
    pos_ax.plot([], [], color="0.6", linestyle=":", label="joint")
    pos_ax.set_ylabel("position (m)")
    pos_ax.legend(loc="upper left", fontsize=7, ncol=2)
    pos_ax.set_title("position, speed, forces and detector score against time", fontsize=10)
    speed_ax.plot(t, a["speed"], color="tab:blue", label="speed")
    speed_ax.axhline(0.0, color="0.5", linewidth=0.8)
    speed_ax.set_ylabel("speed (m/s)")
    ts = np.arange(a["forces"].shape[0]) * trace.sample_period_s + trace.sample_period_s
    force_ax.plot(ts, a["forces"][:, 0], color="k", linewidth=0.6, label="y1 (A)")
    force_ax.plot(ts, a["forces"][:, 1], color="tab:red", linewidth=0.6, alpha=0.8, label="y2 (B)")
    force_ax.set_ylabel("sensor force (N)")
    force_ax.legend(loc="upper right", fontsize=7)
    score_ax.plot(t, a["score"], color="tab:purple")
    score_ax.axhline(1.0, color="tab:red", linestyle="--", linewidth=0.8)
    score_ax.set_ylabel("score / threshold")
    score_ax.set_xlabel("mission time (s)")
    fig.align_ylabels(axes)
    fig.tight_layout()
    save_png(fig, path)
