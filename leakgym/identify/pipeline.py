"""From recordings to an env config overlay: sort taps from runs, fit the drum and the noise, write overlay and report.

The overlay is an environment YAML holding only the identified values (``drum``, ``noise``
and ``sensor`` sections); ``gym.make(ID, config="identified.yaml")``, ``train.py inspect --config``,
a dataset config's ``simulator: identified.yaml`` and a policy's ``env_kwargs.config`` read it
over the env version's own settings.
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..config.checks import ConfigError
from ..envs.config import LATEST_VERSION, build_config
from ..io.atomic import atomic_open
from ..io.jsonfiles import atomic_write_json, json_safe
from ..recordings import Recording, resample
from .drum import DrumFit, fit_drum
from .noise import NoiseFit, fit_noise

TAP_THRESHOLD = 12.0  # a recording at rest whose peak exceeds this many noise std holds a tap


@dataclass(frozen=True)
class Identification:
    """Both fits and the base configuration they were made against."""

    drum: DrumFit
    noise: NoiseFit
    version: str
    base: Any  # InspectionConfig

    def overlay(self) -> dict:
        """The env config overlay: the identified drum fields, noise fields and FSR hysteresis fraction."""
        d = self.drum.drum
        drum = {
            "inertia_xx": float(d.inertia_xx),
            "inertia_yy": float(d.inertia_yy),
            "spring_damping": [float(v) for v in d.spring_damping],
            "bearing_damping_theta": float(d.bearing_damping_theta),
            "bearing_damping_psi": float(d.bearing_damping_psi),
            "sensor_angles_rad": [float(v) for v in d.sensor_angles_rad],
        }
        noise = {}
        for name, est in self.noise.estimates.items():
            if est.identified:
                field = self.noise.correlation_field if name == "roughness_correlation" else name
                noise[field] = float(est.value)
        out = {"drum": drum, "noise": noise}
        hysteresis = self.drum.estimates.get("hysteresis_fraction")
        if hysteresis is not None and hysteresis.identified:
            out["sensor"] = {"hysteresis_fraction": float(hysteresis.value)}
        return out

    def report(self) -> dict:
        return {
            "env_version": self.version,
            "drum": self.drum.to_dict(),
            "noise": self.noise.to_dict(),
            "overlay": self.overlay(),
            "not_identified": {
                "drum": (
                    "sensor stiffness and radius, spring stiffness and radii, lever arm R (the tap size is unknown)"
                ),
                "noise": [n for n, e in self.noise.estimates.items() if not e.identified]
                + [
                    n
                    for n in ("hysteresis_fraction",)
                    if not (n in self.drum.estimates and self.drum.estimates[n].identified)
                ]
                + ["FSR curve", "hysteresis turning scale and floor", "stick_slip_speed", "roughness_ref_speed"],
            },
        }


def split_recordings(recordings) -> tuple[list[Recording], list[Recording]]:
    """Taps (at rest, with a response far above the noise) and noise runs (the others)."""
    taps, runs = [], []
    for rec in recordings:
        if rec.at_rest:
            y = rec.forces
            head = max(10, y.shape[0] // 20)
            noise = np.median(np.abs(np.diff(y[:head], axis=0))) / (0.6745 * math.sqrt(2.0)) + 1e-9
            if np.max(np.abs(y - np.median(y[:head], axis=0))) > TAP_THRESHOLD * noise:
                taps.append(rec)
                continue
        runs.append(rec)
    return taps, runs


def identify(
    recordings,
    version: str = LATEST_VERSION,
    config=None,
    progress: Callable[[str], None] | None = None,
) -> Identification:
    """Identify the drum and the noise model from ``recordings``.

    Parameters
    ----------
    recordings : sequence of Recording
        Taps of the drum at rest and leak-free runs (see :func:`split_recordings`); all are
        resampled to the env's ``timing.sample_rate_hz``.
    version : str
        Env version whose settings are the base (what is not identified keeps its value).
    config : str or mapping, optional
        An env YAML merged over the version's settings first (e.g. the robot's known geometry).
    progress : callable, optional
        Called with a line of text per stage.

    Returns
    -------
    Identification
    """
    say = progress or (lambda _line: None)
    base = build_config(config, version=version)
    rate = base.timing.sample_rate_hz
    recordings = [resample(rec, rate) for rec in recordings]
    taps, runs = split_recordings(recordings)
    if not taps:
        raise ConfigError("no tap recording found (the robot at rest, the drum tapped); the drum cannot be identified")
    if not runs:
        raise ConfigError(
            "no leak-free run found (a recording moving at constant speed); the noise cannot be identified"
        )
    say(f"drum: fitting {len(taps)} tap recording(s)")
    drum_fit = fit_drum(taps, base=base.drum, sensor=base.sensor)
    for name, est in drum_fit.estimates.items():
        say(f"  {name} = {est.value:.6g} (95 % interval {est.low:.6g} .. {est.high:.6g})")
    say(f"noise: fitting {len(runs)} run(s) at {', '.join(f'{np.median(np.abs(r.speed)):.2f}' for r in runs)} m/s")
    noise_fit = fit_noise(runs, drum_fit.drum, base=base.noise, sensor=base.sensor, drum_estimates=drum_fit.estimates)
    for name, est in noise_fit.estimates.items():
        text = (
            f"{est.value:.6g} (95 % interval {est.low:.6g} .. {est.high:.6g})" if est.identified else "not identified"
        )
        say(f"  {name} = {text}")
    return Identification(drum=drum_fit, noise=noise_fit, version=version, base=base)


def write_overlay(result: Identification, path: str | os.PathLike) -> None:
    """Write the overlay YAML atomically, with a header saying what it is and how to use it."""
    header = (
        "# Env config overlay identified from recordings (train.py identify).\n"
        f"# Base: leakgym env version {result.version}; only identified values are set.\n"
        '# Use: gym.make("leakgym/PipeInspection-' + result.version + '", config="THIS.yaml"), or\n'
        "# simulator: THIS.yaml in a dataset config, or --set env_kwargs.config=THIS.yaml for a policy.\n"
    )
    text = header + yaml.safe_dump(result.overlay(), sort_keys=False, default_flow_style=None)
    with atomic_open(path, "w") as handle:
        handle.write(text)


def write_report(result: Identification, out: str | os.PathLike, figures: bool = True) -> list[Path]:
    """Write ``report.json`` and (with ``figures``) the PNG figures to ``out``; returns the paths."""
    out = Path(out)
    paths = [out / "report.json"]
    atomic_write_json(paths[0], json_safe(result.report()))
    if figures:
        paths += _figures(result, out)
    return paths


def _save(fig, path: Path) -> None:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    with atomic_open(path, "wb") as handle:
        handle.write(buffer.getvalue())


def _figures(result: Identification, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    taps = result.drum.taps
    fig, axes = plt.subplots(len(taps), 2, figsize=(10, 2.4 * len(taps)), squeeze=False, sharex=True)
    for i, (tap, sim) in enumerate(zip(taps, result.drum.simulated)):
        for j, name in enumerate(("sensor A", "sensor B")):
            ax = axes[i, j]
            ax.plot(tap.t, tap.y[:, j], lw=0.8, label="measured")
            ax.plot(tap.t, sim[:, j] - sim[0, j] * 0, lw=0.8, label="simulated (fit)")
            ax.plot(tap.t, tap.y[:, j] - sim[:, j], lw=0.6, color="0.5", label="residual")
            ax.set_title(f"{tap.source}: {name}", fontsize=8)
            ax.set_ylabel("force, N")
    axes[0, 0].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("time from cut, s")
    fig.tight_layout()
    paths.append(out / "drum_responses.png")
    _save(fig, paths[-1])
    plt.close(fig)

    spectra = result.noise.spectra
    fig, axes = plt.subplots(len(spectra), 2, figsize=(10, 2.4 * len(spectra)), squeeze=False, sharex=True)
    for i, (run, model) in enumerate(zip(spectra, result.noise.model_spectra)):
        for j, name in enumerate(("theta", "psi")):
            ax = axes[i, j]
            ax.loglog(run.f, run.p[:, j], lw=0.6, label="measured (Welch)")
            ax.loglog(run.f, model[:, j], lw=1.0, label="model (fit)")
            ax.set_title(f"{run.source}: {name} axis", fontsize=8)
            ax.set_ylabel("rad^2/Hz")
    axes[0, 0].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("frequency, Hz")
    fig.tight_layout()
    paths.append(out / "noise_spectra.png")
    _save(fig, paths[-1])
    plt.close(fig)

    fig, axes = plt.subplots(1, 1, figsize=(8, 3))
    for run, model in zip(spectra, result.noise.model_spectra):
        axes.semilogx(run.f, np.log(run.p.sum(axis=1) / model.sum(axis=1)), lw=0.5, label=f"{run.speed:.2f} m/s")
    axes.axhline(0.0, color="k", lw=0.5)
    axes.set_xlabel("frequency, Hz")
    axes.set_ylabel("log(measured / model)")
    axes.set_title("spectral residuals", fontsize=9)
    axes.legend(fontsize=7)
    fig.tight_layout()
    paths.append(out / "noise_residuals.png")
    _save(fig, paths[-1])
    plt.close(fig)
    return paths
