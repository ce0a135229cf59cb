"""Figures of the v1 physical envelope, written to docs/ as PNG.

    python benchmarks/physics_figures.py --out docs

- ``v1_stopped_over_leak.png``: a robot that stops over a 2 mm leak at 2 bar; v1's
  presliding friction keeps the drum deflected, v0's ``tanh(v / v_eps)`` lets it spring back.
- ``v1_roughness.png``: the wall-roughness torque at 0.1 and 1.0 m/s against distance and
  time, v1 (a spatial field, 5 mm correlation length) beside v0 (2 ms correlation time).
- ``v1_fsr_hysteresis.png``: the v1 FSR's reading against the applied force, over a full
  loop and over a leak-sized loop at the preload, with and without the divider curve.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from leakgym.envs.config import build_config  # noqa: E402
from leakgym.physics import contact, kernel_columns  # noqa: E402
from leakgym.physics.model_params import NoiseParams  # noqa: E402
from leakgym.physics.noise import fsr_reading_v1, hysteresis_update, roughness_intensity  # noqa: E402
from leakgym.scenario import Scenario, feature_row  # noqa: E402
from leakgym.simulator import BatchSimulator  # noqa: E402


def stopped_over_leak(version: str, noise: bool, seconds: float = 2.5):
    """Time, speed, tilt (deg) and sensor readings of a robot that stops on a leak at x = 1 m."""
    params = build_config(version=version).simulator
    if not noise:
        params = dataclasses.replace(params, noise=NoiseParams.off())
    row = feature_row(
        contact.FEATURE_LEAK, 1.0, math.pi / 3, 2e-3, 2e5, params.contact.band_length, params.contact.approach_length
    )
    sc = Scenario(row[None], np.zeros(0), 2e5, params.drum.lumped(), 12345, 0.0, 5.0)
    sim = BatchSimulator(params, 1, samples_per_step=1)
    speed = 0.3
    sim.load(0, sc, position=0.8, speed=speed)
    brake = 1.0 - speed * params.robot.speed_time_constant_s
    n = int(seconds / params.timing.sample_period_s)
    t, v, tilt, y = np.arange(n) * params.timing.sample_period_s, np.zeros(n), np.zeros(n), np.zeros((n, 2))
    for j in range(n):
        out = sim.step(np.array([speed / params.robot.max_speed if sim.position[0] < brake else 0.0]))
        v[j] = sim.speed[0]
        tilt[j] = math.degrees(math.hypot(sim.drum_state[0, 0], sim.drum_state[0, 2]))
        y[j] = out.forces[0, -1]
    return t, v, tilt, y


def plot_stopped(out: pathlib.Path) -> None:
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    runs = {
        ("v0", False): ("v0, tanh(v/v_eps) friction", "tab:gray", "--"),
        ("v1", False): ("v1, presliding (Dahl) friction", "tab:red", "-"),
        ("v1", True): ("v1, with v1 noise and FSR", "tab:blue", "-"),
    }
    for (version, noise), (label, color, style) in runs.items():
        t, v, tilt, y = stopped_over_leak(version, noise)
        if not noise:
            axes[0].plot(t, v, color=color, ls=style, label=label)
        axes[1].plot(t, tilt, color=color, ls=style, lw=1.2, label=label)
        axes[2].plot(t, y[:, 0], color=color, ls=style, lw=1.0, label=label)
    axes[0].set_ylabel("speed (m/s)")
    axes[0].set_title("Robot stops on a 2 mm leak at 2 bar (phi = 60 deg, mu = 0.5)")
    axes[1].set_ylabel("drum tilt (deg)")
    axes[2].set_ylabel("sensor A reading (N)")
    axes[2].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "v1_stopped_over_leak.png", dpi=110)
    plt.close(fig)


def roughness_trace(version: str, speed: float, distance: float = 0.15):
    """Position (m), time (s) and roughness torque about x (N m) at constant ``speed``."""
    params = build_config(version=version).simulator
    noise = dataclasses.replace(
        NoiseParams.off(),
        roughness=True,
        **{
            k: getattr(params.noise, k)
            for k in (
                "roughness_model",
                "roughness_correlation_length",
                "roughness_exponent",
                "roughness_std_at_ref",
                "roughness_correlation_time_s",
            )
        },
    )
    params = dataclasses.replace(params, noise=noise)
    sc = Scenario(np.zeros((1, contact.FEATURE_COLUMNS)), np.zeros(0), 2e5, params.drum.lumped(), 99, 0.0, 24.0)
    sim = BatchSimulator(params, 1, samples_per_step=1)
    sim.load(0, sc, position=0.0, speed=speed)
    n = int(distance / speed / params.timing.sample_period_s)
    x, torque = np.zeros(n), np.zeros(n)
    sigma = roughness_intensity(speed, noise.roughness_std_at_ref, noise.roughness_ref_speed, noise.roughness_exponent)
    for j in range(n):
        sim.step(np.array([speed / params.robot.max_speed]))
        x[j] = sim.position[0]
        state = sim.robot_state[0, kernel_columns.R_ROUGH_X]
        torque[j] = sigma * state if noise.roughness_model == "spatial" else state
    return x, np.arange(1, n + 1) * params.timing.sample_period_s, torque


def plot_roughness(out: pathlib.Path) -> None:
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5))
    for col, version in enumerate(("v1", "v0")):
        for speed, color in ((0.1, "tab:blue"), (1.0, "tab:red")):
            x, t, torque = roughness_trace(version, speed)
            keep = x < 0.05
            axes[0, col].plot(x[keep] * 1e3, torque[keep] * 1e3, color=color, lw=1.0, label=f"{speed} m/s")
            keep = t < 0.05
            axes[1, col].plot(t[keep] * 1e3, torque[keep] * 1e3, color=color, lw=1.0, label=f"{speed} m/s")
        title = (
            "v1: spatial field, L = 5 mm, sigma ~ |v|^0.25"
            if version == "v1"
            else "v0: temporal OU, tau = 2 ms, sigma ~ |v|"
        )
        axes[0, col].set_title(title, fontsize=10)
        axes[0, col].set_xlabel("distance travelled (mm)")
        axes[1, col].set_xlabel("time (ms)")
    for ax in axes.ravel():
        ax.set_ylabel("roughness torque M_x (mN m)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    fig.suptitle("Wall-roughness torque at 0.1 and 1.0 m/s")
    fig.tight_layout()
    fig.savefig(out / "v1_roughness.png", dpi=110)
    plt.close(fig)


def fsr_loop(total_forces, params, nonlinear: bool):
    s = params.sensor
    h = s.hysteresis_fraction
    state, previous, readings = 0.0, s.preload, []
    for total in total_forces:
        state = hysteresis_update(state, total, previous, s.hysteresis_log_scale, s.hysteresis_force_floor)
        previous = total
        reading, _ = fsr_reading_v1(
            total - s.preload,
            0.0,
            0.0,
            s.preload,
            s.saturation,
            0.0,
            h,
            state,
            0.0,
            s.fsr_half_force,
            s.fsr_exponent,
            1.0 if nonlinear else 0.0,
        )
        readings.append(reading)
    return np.asarray(readings)


def plot_fsr(out: pathlib.Path) -> None:
    params = build_config(version="v1").simulator
    p = params.sensor.preload
    up = np.geomspace(0.2, 18.0, 800)
    full = np.concatenate([np.linspace(p, 0.2, 100), up, up[::-1]])
    small_up = np.linspace(p, p + 0.6, 200)
    small = np.concatenate([small_up, small_up[::-1], small_up, small_up[::-1]])
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.8))
    for nonlinear, color, label in (
        (False, "tab:blue", "hysteresis only"),
        (True, "tab:red", "hysteresis + divider curve (v1)"),
    ):
        axes[0].plot(full, fsr_loop(full, params, nonlinear), color=color, label=label)
        axes[1].plot(small, fsr_loop(small, params, nonlinear), color=color, label=label)
    for ax in axes:
        lims = ax.get_xlim()
        ax.plot(lims, lims, color="k", lw=0.8, ls=":", label="ideal")
        ax.set_xlabel("total force on the FSR (N)")
        ax.set_ylabel("reading, untared (N)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    h = params.sensor.hysteresis_fraction
    axes[0].set_title(f"Full loop 0.2 -> 18 N: saturated width h c(F), h = {h:.0%}", fontsize=10)
    axes[1].set_title(
        f"Leak-sized loops at the {p:.0f} N preload (rho = {params.sensor.hysteresis_log_scale})", fontsize=10
    )
    fig.tight_layout()
    fig.savefig(out / "v1_fsr_hysteresis.png", dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs")
    args = parser.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    plot_stopped(out)
    plot_roughness(out)
    plot_fsr(out)
    print(f"wrote {out}/v1_stopped_over_leak.png, v1_roughness.png, v1_fsr_hysteresis.png")


if __name__ == "__main__":
    main()
