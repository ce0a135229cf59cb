"""Round trips of identification: hidden robots simulated, written as CSV and .mat, read back, identified, scored.

One round trip (:func:`round_trip`) draws a robot from :func:`.synthetic.draw_hidden`,
simulates its taps and leak-free runs, writes them as a CSV and a MATLAB file, reads both
back (they must agree with what was written), identifies the drum and the noise from one of
them and reports, per parameter, whether the truth lies in the reported 95 % interval. With
``detector=True`` it also measures what the calibration costs a detector
(:func:`detector_loss`): the matched filter calibrated on the identified simulator against
the one calibrated on the true simulator, both scoring the same traces of the true robot.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..envs.config import LATEST_VERSION
from ..recordings import read_recordings, write_csv, write_mat
from ..simulator import BatchSimulator, SimulatorParams
from .drum import drum_truth
from .noise import noise_truth
from .pipeline import Identification, identify
from .synthetic import DEFAULT_RUN_SPEEDS, base_simulator, draw_hidden, simulate_runs, simulate_taps

FORMATS = ("csv", "mat")


@dataclass(frozen=True)
class RoundTrip:
    """What one round trip measured.

    Attributes
    ----------
    seed : int
    source_format : str
        ``"csv"`` or ``"mat"``: the file the identification read.
    truth : dict of str to float
        The hidden values, under the estimates' names.
    identification : Identification
    covered : dict of str to bool or None
        Per parameter: the truth lies in the 95 % interval (``None``: not identified, kept at
        the base value).
    detector : dict or None
        :func:`detector_loss`'s figures, when asked for.
    """

    seed: int
    source_format: str
    truth: dict
    identification: Identification
    covered: dict
    detector: dict | None

    def to_dict(self) -> dict:
        estimates = {**self.identification.drum.estimates, **self.identification.noise.estimates}
        return {
            "seed": self.seed,
            "source_format": self.source_format,
            "parameters": {
                name: {
                    "truth": float(self.truth[name]),
                    "value": float(est.value),
                    "interval_95": [float(est.low), float(est.high)],
                    "identified": bool(est.identified),
                    "covered": self.covered[name],
                }
                for name, est in estimates.items()
            },
            "detector": self.detector,
        }


def _same_recordings(a, b) -> bool:
    return len(a) == len(b) and all(
        np.array_equal(getattr(x, name), getattr(y, name))
        for x, y in zip(a, b)
        for name in ("time", "force_a", "force_b", "speed")
    )


def round_trip(
    seed: int,
    workdir: str | os.PathLike,
    *,
    run_speeds=DEFAULT_RUN_SPEEDS,
    run_duration_s: float = 8.0,
    tap_duration_s: float = 0.5,
    detector: bool = True,
    detector_options: dict | None = None,
    version: str = LATEST_VERSION,
) -> RoundTrip:
    """One hidden robot through files and identification (see the module docstring).

    Parameters
    ----------
    seed : int
        Seeds the draw, the recordings' noise and the detector traces
        (``numpy.random.default_rng(seed)``).
    workdir : path
        Folder for the two recording files (created).
    run_speeds : sequence of float
        Speeds of the leak-free runs, m/s (0: at rest).
    run_duration_s, tap_duration_s : float
        Length of each run and each tap recording, s.
    detector : bool
        Measure :func:`detector_loss` too.
    detector_options : dict, optional
        Keyword arguments of :func:`detector_loss`.
    version : str
        Env version whose simulator the robot is drawn around.

    Returns
    -------
    RoundTrip
    """
    rng = np.random.default_rng(seed)
    base = base_simulator(version)
    hidden = draw_hidden(rng, base)
    recordings = simulate_taps(hidden, rng, duration_s=tap_duration_s) + simulate_runs(
        hidden, rng, speeds=run_speeds, duration_s=run_duration_s
    )
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    paths = {"csv": workdir / f"robot_{seed}.csv", "mat": workdir / f"robot_{seed}.mat"}
    write_csv(recordings, paths["csv"], comment=f"SIMULATED recording (leakgym round trip, seed {seed})")
    write_mat(recordings, paths["mat"])
    read = {fmt: read_recordings(path) for fmt, path in paths.items()}
    for fmt, back in read.items():
        if not _same_recordings(back, recordings):
            raise AssertionError(f"{paths[fmt]}: the recordings read back differ from those written")
    source_format = FORMATS[seed % len(FORMATS)]
    result = identify(read[source_format], version=version)
    truth = {
        **drum_truth(hidden.drum),
        "hysteresis_fraction": hidden.simulator.sensor.hysteresis_fraction,
        **noise_truth(hidden.simulator.noise),
    }
    estimates = {**result.drum.estimates, **result.noise.estimates}
    covered = {name: (bool(est.covers(truth[name])) if est.identified else None) for name, est in estimates.items()}
    loss = None
    if detector:
        identified = base_simulator(version, **result.overlay())
        loss = detector_loss(hidden.simulator, identified, rng, **(detector_options or {}))
    return RoundTrip(seed, source_format, truth, result, covered, loss)


def _leak_section(params: SimulatorParams, length_m: float, diameter_mm) -> SimulatorParams:
    scenario = dataclasses.replace(
        params.scenario,
        section_length=length_m,
        joints=False,
        deposits=False,
        leak_count_range=(1, 1),
        leak_diameter_mm_range=tuple(diameter_mm),
        leak_at_joint_fraction=0.0,
    )
    return dataclasses.replace(params, scenario=scenario)


def detector_loss(
    true_params: SimulatorParams,
    identified_params: SimulatorParams,
    rng: np.random.Generator,
    *,
    speeds=(0.3, 0.8),
    robots_per_speed: int = 8,
    section_m: float = 6.0,
    diameter_mm=(0.7, 1.5),
    tolerance_m: float = 0.2,
    exceedance_score: float = 3.0,
    window_samples: int = 128,
    speed_bins: int = 4,
    calibration_samples: int = 20_000,
) -> dict:
    """What a matched filter calibrated on the identified simulator loses against one calibrated on the truth.

    Both detectors (:class:`leakgym.detectors.matched_filter.MatchedFilterDetector`, at the
    design rate of 1 false alarm per km) score the same traces of the true robot: at each
    speed, ``robots_per_speed`` robots drive a ``section_m`` section holding one leak of
    diameter log-uniform in ``diameter_mm`` (small leaks, where detection is marginal and a
    miscalibration shows). A leak counts as detected when an alarm's estimated event lies
    within ``tolerance_m`` of it; the other alarms are false alarms. Far from the leak, the
    share of windows scoring at least ``exceedance_score`` measures the leak-free score's
    calibration (``exp(-exceedance_score)`` scaled by the travel term if the noise model
    were exact) with far more counts than alarms give.

    Returns
    -------
    dict
        ``detection_rate`` and ``false_alarms`` and ``exceedance`` per detector
        (``"true"``, ``"identified"``), ``leaks``, ``km``, and ``detection_loss`` (true minus
        identified detection rate) and ``exceedance_ratio`` (identified over true).
    """
    from ..detectors.matched_filter import MatchedFilterDetector
    from ..detectors.scan import scan_trace

    options = {
        "window_samples": window_samples,
        "speed_bins": speed_bins,
        "min_speed": min(speeds) / 1.5,
        "calibration_samples": calibration_samples,
    }
    detectors = {
        "true": MatchedFilterDetector(true_params, **options),
        "identified": MatchedFilterDetector(identified_params, **options),
    }
    section = _leak_section(true_params, section_m, diameter_mm)
    rate = section.timing.sample_rate_hz
    margin = section.scenario.start_margin
    counts = {name: {"detected": 0, "false_alarms": 0, "exceed": 0, "windows": 0} for name in detectors}
    leaks, metres = 0, 0.0
    for v in speeds:
        samples = int((section_m - 2.0 * margin) / v * rate)
        sim = BatchSimulator(section, robots_per_speed, samples_per_step=samples)
        scenarios = [section.sample_scenario(rng) for _ in range(robots_per_speed)]
        for i, scenario in enumerate(scenarios):
            sim.load(i, scenario, position=margin, speed=float(v))
        out = sim.step(np.full(robots_per_speed, v / section.robot.max_speed))
        for i, scenario in enumerate(scenarios):
            position, speed = out.kinematics[i, :, 0], out.kinematics[i, :, 1]
            leak_at = scenario.leak_positions
            leaks += leak_at.size
            metres += float(position[-1] - position[0])
            for name, det in detectors.items():
                scan = scan_trace(det, out.forces[i], speed, scenario.pressure)
                alarm_at = position[np.clip(scan.event[scan.alarms(det.threshold)], 0, samples - 1)]
                near = np.abs(alarm_at[:, None] - leak_at[None, :]) <= tolerance_m
                c = counts[name]
                c["detected"] += int(np.sum(near.any(axis=0)))
                c["false_alarms"] += int(np.sum(~near.any(axis=1)))
                window_at = position[np.clip(scan.event, 0, samples - 1)]
                quiet = np.all(np.abs(window_at[:, None] - leak_at[None, :]) > 2.0 * tolerance_m, axis=1)
                c["windows"] += int(np.sum(quiet))
                c["exceed"] += int(np.sum(scan.score[quiet] >= exceedance_score))
    figures = {
        name: {
            "detection_rate": c["detected"] / max(leaks, 1),
            "false_alarms": c["false_alarms"],
            "exceedance": c["exceed"] / max(c["windows"], 1),
        }
        for name, c in counts.items()
    }
    true_exceed = figures["true"]["exceedance"]
    return {
        **figures,
        "leaks": leaks,
        "km": metres / 1000.0,
        "speeds_m_s": list(map(float, speeds)),
        "diameter_mm": list(map(float, diameter_mm)),
        "detection_loss": figures["true"]["detection_rate"] - figures["identified"]["detection_rate"],
        "exceedance_ratio": figures["identified"]["exceedance"] / true_exceed if true_exceed > 0 else math.nan,
    }
