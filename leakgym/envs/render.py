"""rgb_array frames of one robot: drum tilt, recent force traces and the pipe map."""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..physics import kernel_columns


def render_frame(core, row: int, width_px: int = 720, height_px: int = 360) -> np.ndarray:
    """Draw robot ``row`` of an :class:`~leakgym.envs.core.InspectionCore` as (H, W, 3) uint8.

    Left: the drum seen along the pipe axis, with the tilt vector ``(psi, -theta)`` scaled
    to degrees and the detector's angle estimate. Top right: the recent traces of both
    sensors. Bottom right: the section with joints, leaks (found in green), alarms and the
    robot.
    """
    dpi = 72
    fig = Figure(figsize=(width_px / dpi, height_px / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    grid = fig.add_gridspec(2, 2, width_ratios=(1, 2.2), height_ratios=(1.6, 1))
    drum_ax = fig.add_subplot(grid[:, 0])
    trace_ax = fig.add_subplot(grid[0, 1])
    map_ax = fig.add_subplot(grid[1, 1])

    theta, _, psi, _ = core.sim.drum_state[row]
    tilt_deg = np.degrees([psi, -theta])
    circle = np.linspace(0.0, 2.0 * np.pi, 200)
    drum_ax.plot(np.cos(circle), np.sin(circle), color="0.3")
    for angle, name in ((np.pi / 4, "A"), (3 * np.pi / 4, "B")):
        drum_ax.plot(np.cos(angle), np.sin(angle), "o", color="tab:blue")
        drum_ax.annotate(name, (1.12 * np.cos(angle), 1.12 * np.sin(angle)), ha="center", va="center")
    scale = 1.0 / max(2.0, float(np.hypot(*tilt_deg)))
    drum_ax.arrow(
        0.0, 0.0, tilt_deg[0] * scale, tilt_deg[1] * scale, width=0.03, color="tab:red", length_includes_head=True
    )
    score = core.score[row] / max(float(core.detector.threshold), 1e-12)
    if score > 0.2:
        phi = core.phi_hat[row]
        drum_ax.plot([0, 1.05 * np.cos(phi)], [0, 1.05 * np.sin(phi)], "--", color="tab:orange", alpha=min(1.0, score))
    drum_ax.set_xlim(-1.3, 1.3)
    drum_ax.set_ylim(-1.3, 1.3)
    drum_ax.set_aspect("equal")
    drum_ax.set_axis_off()
    drum_ax.set_title(f"tilt {np.hypot(*tilt_deg):.2f} deg", fontsize=10)

    n = core.obs_window
    t_ms = (np.arange(n) - n + 1) * core.config.timing.sample_period_s * 1e3
    trace_ax.plot(t_ms, core.forces[row, -n:, 0], "k--", label="y1 (A)")
    trace_ax.plot(t_ms, core.forces[row, -n:, 1], "r-", label="y2 (B)")
    trace_ax.set_xlabel("time (ms)", fontsize=8)
    trace_ax.set_ylabel("force (N)", fontsize=8)
    trace_ax.legend(loc="upper left", fontsize=7)
    trace_ax.set_title(
        f"speed {core.sim.robot_state[row, kernel_columns.R_SPEED]:+.2f} m/s   score {score:.2f} x threshold",
        fontsize=10,
    )

    length = core.sim.section_length[row]
    map_ax.hlines(0.0, 0.0, length, color="0.5", linewidth=6)
    joints = core.joints[row][np.isfinite(core.joints[row])]
    map_ax.vlines(joints, -0.5, 0.5, color="0.2", label="joints")
    k = core.leak_count[row]
    found = core.leak_found[row, :k]
    leaks = core.leak_position[row, :k]
    map_ax.plot(leaks[~found], np.zeros((~found).sum()), "x", color="tab:red", markersize=10, label="leak")
    map_ax.plot(leaks[found], np.zeros(found.sum()), "o", color="tab:green", markersize=8, label="found")
    map_ax.plot([core.sim.robot_state[row, kernel_columns.R_POSITION]], [0.0], ">", color="tab:blue", markersize=10)
    map_ax.set_xlim(-0.2, length + 0.2)
    map_ax.set_ylim(-1, 1)
    map_ax.set_yticks([])
    map_ax.set_xlabel("position (m)", fontsize=8)
    map_ax.legend(loc="upper right", fontsize=7, ncol=3)
    fig.tight_layout()
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()
