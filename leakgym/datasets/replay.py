"""Replays of a stored dataset's passes through the simulator: noise-free, with and without the leak.

A dataset's traces are reproducible from its manifest: each batch of a split is drawn from
its own random stream (:func:`.generate.split_tasks`), so the same draws run through the
same simulator give the same passes. Replayed with every noise source off, with and without
the leak (same speed profile, drum, section physics, joints and deposits), they give the
exact noise-free leak response ``s = m1 - m0`` of every trace and the noise-free pass ``m0``
the leak sits on; ``x - m0`` is then the trace's noise (plus whatever the noise does to the
FSR's nonlinear reading of the leak). For a trace without a leak, ``s`` is the response of
the leak its row drew (every row draws an angle, diameter and pressure), placed where its
feature passes: the leak the trace could have held.

Noise-only traces for the noise model (:func:`noise_traces`) are clean-pipe passes at
constant speed with the split's noise setting, drawn on a stream of their own.

The same replays with the leak's angle, diameter or position moved by a small step either
way give the response's derivatives by central differences (:func:`leak_gradients`): the
Jacobian of the Cramér-Rao bound under the pipe noise (:mod:`leakgym.estimation.pipe_crb`).

"Noise-free" turns off the noise sources of :class:`~leakgym.physics.model_params.NoiseParams`
(white sensor noise, roughness, vibration, drift, stick-slip) and the ADC quantisation; the
FSR's deterministic model (preload, compression-only reading, saturation, nonlinear curve,
hysteresis) stays, so ``s`` is what the sensor would read of the leak without noise.
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from collections.abc import Iterator
from typing import Any

import numpy as np

from ..config.checks import ConfigError
from ..simulator import SimulatorParams
from .config import KIND_CLEAN, DatasetConfig, SamplingParams
from .generate import LeakShift, simulate_batch, simulate_task, split_tasks

# Fields of a replayed batch (see leak_responses).
REPLAY_FIELDS = ("rows", "quiet", "response", "passing_speed", "passing_sample", "leak_position", "crossings")


def noise_free(params: SimulatorParams) -> SimulatorParams:
    """``params`` with every noise source and the ADC quantisation off (the FSR model kept)."""
    noise = dataclasses.replace(
        params.noise, sensor_white=False, roughness=False, vibration=False, drift=False, stick_slip=False
    )
    return dataclasses.replace(params, noise=noise, sensor=dataclasses.replace(params.sensor, adc_lsb=0.0))


def _passing(data: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Sample at which each simulated leak is nearest the membrane centre, and |speed| there."""
    position = np.asarray(data["position"], dtype=np.float64)
    target = np.asarray(data["leak_position"], dtype=np.float64)
    sample = np.argmin(np.abs(position - np.nan_to_num(target)[:, None]), axis=1)
    speed = np.abs(np.asarray(data["speed"], dtype=np.float64)[np.arange(sample.size), sample])
    return sample, speed


def crossings(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Times each trace's membrane centre passes its ``target`` (m): 2 or more where a reversal
    takes the robot back over it within the trace (a recrossed leak)."""
    side = np.asarray(position, dtype=np.float64) >= np.asarray(target, dtype=np.float64)[:, None]
    return np.count_nonzero(side[:, 1:] != side[:, :-1], axis=1)


def leak_responses(config: DatasetConfig, seed: int, split: str, stop: int | None = None) -> Iterator[dict[str, Any]]:
    """Replay the first ``stop`` traces of ``split`` (all when None) batch by batch, noise-free.

    Parameters
    ----------
    config : DatasetConfig
        The dataset's config (``TraceDataset.config``).
    seed : int
        The dataset's seed (``manifest["seed"]``).
    split : str
    stop : int, optional
        Replay only the batches holding traces ``0 .. stop - 1``.

    Yields
    ------
    dict
        Per batch: ``rows`` (n,) the traces' indices in the split; ``quiet`` (n, L, 2) N, the
        noise-free pass without the leak (``m0``); ``response`` (n, L, 2) N, the noise-free
        pass with the leak minus ``quiet`` (``s``); ``passing_speed`` (n,) m/s, ``|v|`` when
        the leak (present or hypothetical) is nearest the membrane centre, and
        ``passing_sample`` (n,) that trace sample; ``leak_position`` (n,) m; ``crossings``
        (n,), the times the membrane centre passes the leak in the trace (:func:`crossings`);
        and the replay's ``kind`` and ``event_sample`` (to check against the stored labels).

    Raises
    ------
    ConfigError
        Naming the split, for an unknown split.
    """
    if split not in config.splits:
        raise ConfigError(f"split={split!r}: the dataset has splits {sorted(config.splits)}")
    first = 0
    for params, sampling, cfg, n, task_seed, name, batch in split_tasks(config, seed, split):
        if stop is not None and first >= stop:
            return
        quiet_params = noise_free(params)
        with_leak = simulate_task(quiet_params, sampling, cfg, n, task_seed, name, batch, leaks="every")
        without = simulate_task(quiet_params, sampling, cfg, n, task_seed, name, batch, leaks="none")
        sample, speed = _passing(with_leak)
        yield {
            "rows": np.arange(first, first + n),
            "quiet": without["forces"].astype(np.float64),
            "response": with_leak["forces"].astype(np.float64) - without["forces"].astype(np.float64),
            "passing_speed": speed,
            "passing_sample": sample,
            "leak_position": with_leak["leak_position"],
            "crossings": crossings(with_leak["position"], with_leak["leak_position"]),
            "kind": with_leak["kind"],
            "event_sample": with_leak["event_sample"],
        }
        first += n


# Parameters of leak_gradients' Jacobian, in its order.
GRADIENT_PARAMETERS = ("phi_rad", "log_diameter", "position_m")


def leak_gradients(
    config: DatasetConfig,
    seed: int,
    split: str,
    stop: int | None = None,
    phi_step_rad: float = 1e-3,
    log_diameter_step: float = 1e-3,
    position_step_m: float = 2e-5,
) -> Iterator[dict[str, Any]]:
    """Derivatives of every trace's noise-free leak response by central differences of the replay.

    The leak of each trace (the drawn one, or for a leak-free trace the one its row drew, as
    in :func:`leak_responses`) is moved by ``+-h`` in its angle, ``ln`` of its diameter and
    its axial position, one at a time, and the noise-free pass is simulated again: six
    replays per batch. Pressure, speed profile and every other feature stay.

    Parameters
    ----------
    config, seed, split, stop
        As :func:`leak_responses`.
    phi_step_rad, log_diameter_step, position_step_m : float
        The steps ``h``.

    Yields
    ------
    dict
        Per batch: ``rows`` (n,); ``jacobian`` (n, 3, L, 2), ``ds / dtheta`` for ``theta`` =
        (phi [rad], ln diameter, position [m]) (:data:`GRADIENT_PARAMETERS`), N per unit;
        ``fz_peak`` (n,) N, the noise-free leak's peak ``|F_z|`` over the trace (the mean of
        the two diameter replays'); ``log_fz_slope`` (n,), ``d ln F_z / d ln diameter`` from
        those two replays; and ``kind``, ``event_sample`` of the replay.

    Raises
    ------
    ConfigError
        Naming the split or the step that does not fit.
    """
    if split not in config.splits:
        raise ConfigError(f"split={split!r}: the dataset has splits {sorted(config.splits)}")
    steps = {"phi_step_rad": phi_step_rad, "log_diameter_step": log_diameter_step, "position_step_m": position_step_m}
    for name, value in steps.items():
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ConfigError(f"{name}={value!r} must be a positive number")
    h = (float(phi_step_rad), float(log_diameter_step), float(position_step_m))
    first = 0
    for params, sampling, cfg, n, task_seed, name, batch in split_tasks(config, seed, split):
        if stop is not None and first >= stop:
            return
        quiet_params = noise_free(params)
        jacobian = np.empty((n, len(h), config.trace_samples(split), 2))
        peaks = []
        for k, step in enumerate(h):
            sides = []
            for sign in (1.0, -1.0):
                shift = LeakShift(**{GRADIENT_PARAMETERS[k]: sign * step})
                sides.append(
                    simulate_task(
                        quiet_params,
                        sampling,
                        cfg,
                        n,
                        task_seed,
                        name,
                        batch,
                        leaks="every",
                        leak_shift=shift,
                        exact_forces=True,
                    )
                )
            jacobian[:, k] = (sides[0]["forces"].astype(np.float64) - sides[1]["forces"].astype(np.float64)) / (
                2 * step
            )
            if GRADIENT_PARAMETERS[k] == "log_diameter":
                peaks = [np.abs(side["truth"][..., 0]).max(axis=1) for side in sides]
        with np.errstate(divide="ignore", invalid="ignore"):
            slope = np.log(peaks[0] / peaks[1]) / (2 * h[1])
        yield {
            "rows": np.arange(first, first + n),
            "jacobian": jacobian,
            "fz_peak": 0.5 * (peaks[0] + peaks[1]),
            "log_fz_slope": np.where(np.isfinite(slope), slope, np.nan),
            "kind": sides[0]["kind"],
            "event_sample": sides[0]["event_sample"],
        }
        first += n


def noise_sampling(sampling: SamplingParams, speed_range: tuple[float, float]) -> SamplingParams:
    """``sampling`` for clean pipe only at constant speeds in ``speed_range`` (its reverse share kept)."""
    return dataclasses.replace(
        sampling,
        leak_fraction=0.0,
        speed_range=(float(speed_range[0]), float(speed_range[1])),
        clean_weight=1.0,
        joint_weight=0.0,
        deposit_weight=0.0,
        speed_change_weight=0.0,
        profiles=dataclasses.replace(
            sampling.profiles, constant=1.0, jitter=0.0, accelerate=0.0, stop=0.0, reversal=0.0
        ),
        leaks_at_joints=False,
    )


def noise_traces(
    config: DatasetConfig, split: str, speed_range: tuple[float, float], n: int, seed: int, stream: int = 0
) -> np.ndarray:
    """``n`` noise-only traces ``(n, L, 2)`` N of ``split``'s noise setting: clean-pipe passes at
    constant speeds uniform in ``speed_range`` (m/s), minus their noise-free pass.

    They are drawn on a stream of their own, ``(seed, split, stream)``, never one of the
    dataset's (a dataset's batch streams are keyed by the batch index alone), in batches of
    the dataset's ``batch_size``.
    """
    if n < 1:
        raise ConfigError(f"noise traces n={n!r} must be at least 1")
    params, sampling = config.split_params(split)
    sampling = noise_sampling(sampling, speed_range)
    quiet_params = noise_free(params)
    parts = []
    for b, start in enumerate(range(0, n, config.batch_size)):
        size = min(config.batch_size, n - start)
        key = np.random.SeedSequence(seed, spawn_key=(zlib.crc32(f"noise:{split}".encode()), stream, b))
        noisy = simulate_batch(params, sampling, config, size, np.random.default_rng(key))
        quiet = simulate_batch(quiet_params, sampling, config, size, np.random.default_rng(key))
        if not np.all(noisy["kind"] == KIND_CLEAN):
            raise RuntimeError("internal error: a noise-only trace holds a feature")
        parts.append(noisy["forces"].astype(np.float64) - quiet["forces"].astype(np.float64))
    return np.concatenate(parts)
