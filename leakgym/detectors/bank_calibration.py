"""Calibration of the GLRT filter bank: builds a :class:`.filter_bank.FilterBank` from the
drum model and simulated leak-free pipe.

The templates and whitening come from :mod:`.templates`, the leak-free noise, its
covariance and the score tails from :mod:`.calibration`; the procedure is set out in
``docs/matched_filter.md``.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from ..simulator import SimulatorParams
from ..threads import single_threaded_blas, torch_threads_kept
from .calibration import (
    block_toeplitz,
    cross_covariance,
    fit_exponential_tail,
    pooled_scales,
    simulate_leak_free,
    tail_excesses,
)
from .filter_bank import FilterBank
from .response import event_responses
from .templates import design_bin, noise_slope, nuisance_complement, template_matrix

# The exponential tail's scale pools the excesses of this many speed bins on each side.
_TAIL_POOL_RADIUS = 2
# Project out the drum's free response to its state at the window start (see the docs).
_FREE_RESPONSE_NUISANCE = True
# Hole diameters (m) of the extra pulse shapes the censored fit of clipped windows tries.
_REFIT_DIAMETERS = (4e-3, 8e-3)


def call_windows(traces: np.ndarray, window: int, stride: int) -> np.ndarray:
    """Flattened windows ending every ``stride`` samples, as the environment passes them."""
    r, t, _ = traces.shape
    ends = np.arange(window - 1, t, stride)
    view = np.lib.stride_tricks.sliding_window_view(traces, window, axis=1)  # (R, T-W+1, 2, W)
    picked = view[:, ends - window + 1]  # (R, calls, 2, W)
    return np.ascontiguousarray(picked.transpose(0, 1, 3, 2)).reshape(-1, 2 * window)


def clip_bounds(sensor) -> tuple[float, float] | None:
    """Readings at which the FSR model (``noise.fsr_reading``) clips, with half an LSB to spare."""
    if not sensor.fsr_effects:
        return None
    lsb = sensor.adc_lsb
    top = round(sensor.saturation / lsb) * lsb if lsb > 0.0 else sensor.saturation
    spare = 0.5 * lsb + 1e-9
    return (-sensor.preload + spare, top - sensor.preload - spare)


def frozen(array: np.ndarray) -> np.ndarray:
    array = np.ascontiguousarray(array)
    array.setflags(write=False)
    return array


@functools.lru_cache(maxsize=8)
def calibrate_bank(
    params: SimulatorParams,
    window_samples: int,
    speed_bins: int,
    min_speed: float,
    lag_margin: int,
    nominal_diameter: float,
    noise_floor: float,
    calibration_samples: int,
    robots_per_bin: int,
    tail_fraction: float,
    seed: int,
) -> FilterBank:
    """Build and calibrate the GLRT bank (cached: the arguments are hashable, params frozen).

    See ``docs/matched_filter.md`` ("Calibration and threshold") for the procedure.
    ``calibration_samples`` leak-free samples are simulated per speed bin, split over
    ``robots_per_bin`` robots. BLAS runs on one thread
    here: its multi-threaded solves round differently, and the bank (so every score and alarm
    downstream) would otherwise depend on the machine's thread count.
    """
    with torch_threads_kept(), single_threaded_blas():
        return _calibrate(
            params,
            window_samples,
            speed_bins,
            min_speed,
            lag_margin,
            nominal_diameter,
            noise_floor,
            calibration_samples,
            robots_per_bin,
            tail_fraction,
            seed,
        )


def _calibrate(
    params,
    window_samples,
    speed_bins,
    min_speed,
    lag_margin,
    nominal_diameter,
    noise_floor,
    calibration_samples,
    robots_per_bin,
    tail_fraction,
    seed,
) -> FilterBank:
    w = window_samples
    steps = params.timing.samples_per_control_step
    ts = params.timing.sample_period_s
    band = steps + 2 * lag_margin
    edges = np.geomspace(min_speed, params.robot.max_speed, speed_bins + 1)
    centres = np.sqrt(edges[:-1] * edges[1:])
    diameters = np.asarray((nominal_diameter,) + tuple(d for d in _REFIT_DIAMETERS if d != nominal_diameter))
    responses = np.stack(
        [event_responses(params.drum, params.contact, ts, centres, w - 1, d) for d in diameters], axis=1
    )  # (B, D, 2W - 1, 2, 2)
    rng = np.random.default_rng(seed)
    # Robots stratified log-uniformly across each bin, so the noise model covers the bin.
    frac = (np.arange(robots_per_bin) + 0.5) / robots_per_bin
    speeds = np.exp(np.log(edges[:-1, None]) + frac[None, :] * np.diff(np.log(edges))[:, None])
    per_robot = -(-calibration_samples // robots_per_bin)
    traces = simulate_leak_free(params, speeds.ravel(), per_robot, rng)
    traces = traces + noise_floor * rng.standard_normal(traces.shape)
    traces = traces.reshape(speed_bins, robots_per_bin, per_robot, 2)
    basis = nuisance_complement(w, params.drum if _FREE_RESPONSE_NUISANCE else None, ts)
    segment = max(4 * w, 512)
    # Per-robot noise cross-covariances; a bin's is their mean (the pooled estimate).
    robot_cov = np.stack(
        [[cross_covariance(traces[b, j : j + 1], w, segment) for j in range(robots_per_bin)] for b in range(speed_bins)]
    )
    designs = [
        design_bin(block_toeplitz(robot_cov[b].mean(axis=0)), template_matrix(responses[b, 0], w), basis, band)
        for b in range(speed_bins)
    ]
    starts = np.asarray([d["start"] for d in designs], dtype=np.int64)
    full_gain = np.stack([d["gain"] for d in designs])
    full_root = np.stack([d["root"] for d in designs])

    def lag_columns(first, count):  # Q and R of lags first .. first + count - 1, per bin
        lags = first[:, None] + np.arange(count)[None, :]
        cols = (2 * lags[:, :, None] + np.arange(2)).reshape(speed_bins, -1)
        return (
            np.take_along_axis(full_gain, cols[:, None, :], axis=2),
            np.take_along_axis(full_root, lags[:, :, None], axis=1),
        )

    gain, root = lag_columns(starts, band)
    wide = min(w, band + 2 * steps)
    wide_start = np.clip(starts - steps, 0, w - wide)
    wide_gain, wide_root = lag_columns(wide_start, wide)
    slopes = []
    for b in range(speed_bins):
        near = slice(max(0, b - 1), b + 2)
        slopes.append(
            noise_slope(gain[b], robot_cov[near].reshape(-1, w, 2, 2), np.log(speeds[near].ravel() / centres[b]))
        )
    bank = FilterBank(
        edges=frozen(edges),
        speeds=frozen(centres),
        lag_start=frozen(starts),
        band=band,
        wide_start=frozen(wide_start),
        wide=wide,
        gain=frozen(gain),
        root=frozen(root),
        wide_gain=frozen(wide_gain),
        wide_root=frozen(wide_root),
        responses=frozen(responses),
        diameters=frozen(diameters),
        clip=clip_bounds(params.sensor),
        noise_slope=frozen(np.asarray(slopes)),
        tails=(),
        lever_arm=float(params.drum.membrane_radius),
        ref_step=float(params.robot.max_speed * steps * ts),
    )
    # Emulated calls on the same leak-free traces: the per-call statistic's tail per bin.
    stats = []
    for b in range(speed_bins):
        y = call_windows(traces[b], w, steps)
        calls = y.shape[0] // robots_per_bin
        bins = np.full(y.shape[0], b)
        stat = bank.statistics(y, bins)[0]
        stats.append(bank.normalise(stat, np.repeat(speeds[b], calls), bins))
    scales = pooled_scales([tail_excesses(t, tail_fraction)[1] for t in stats], _TAIL_POOL_RADIUS)
    tails = tuple(fit_exponential_tail(t, tail_fraction, scale) for t, scale in zip(stats, scales))
    return dataclasses.replace(bank, tails=tails)
