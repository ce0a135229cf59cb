"""Identification: the reading chain's gain, one-line errors from train.py identify, and round trips through files."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from leakgym.identify.sensor import sensor_readings, small_signal_power_gain
from leakgym.identify.synthetic import base_simulator
from leakgym.physics.model_params import SensorParams
from leakgym.recordings import Recording
from leakgym.shipped import example_path, resolve_example


def test_a_linear_chain_has_unit_gain_and_hysteresis_shrinks_small_signals():
    linear = SensorParams(fsr_effects=False)
    assert small_signal_power_gain(linear, 0.01, 1000.0) == pytest.approx(1.0, abs=1e-12)
    sensor = base_simulator().sensor
    # Reference: a white-noise probe through the chain (not the multisine the function uses).
    rng = np.random.default_rng(0)
    from scipy.signal import butter, sosfiltfilt

    x = sosfiltfilt(butter(4, [15.0, 35.0], btype="bandpass", fs=1000.0, output="sos"), rng.standard_normal(20000))
    x *= 0.01 / x.std()
    out = sensor_readings(np.stack([x, x], axis=1), sensor, quantise=False)[:, 0]
    reference = float((out - out.mean()).var() / x.var())
    gain = small_signal_power_gain(sensor, 0.01, 1000.0)
    assert 0.6 < gain < 0.95  # the hysteresis loop: well below a linear chain
    assert gain == pytest.approx(reference, rel=0.03)


def _bad_csv(tmp_path, kind):
    t = np.arange(300) / 1000.0
    header = ["time_s", "force_a_N", "force_b_N", "speed_m_s"]
    rows = [[f"{v:.4f}", "0.01", "-0.02", "0.3"] for v in t]
    if kind == "unit":
        header[1] = "force_a_kN"
    elif kind == "missing":
        header, rows = header[:2] + header[3:], [r[:2] + r[3:] for r in rows]
    elif kind == "gap":
        for r in rows[120:]:
            r[0] = f"{float(r[0]) + 0.2:.4f}"
    elif kind == "nan":
        rows[41][2] = "nan"
    path = tmp_path / f"{kind}.csv"
    path.write_text("\n".join([",".join(header)] + [",".join(r) for r in rows]) + "\n")
    return path


@pytest.mark.parametrize(
    "kind,needles",
    [
        ("unit", ["unit.csv", "column 'force_a_kN'", "'kN'"]),
        ("missing", ["missing.csv", "missing column 'force_b'"]),
        ("gap", ["gap.csv", "column 'time'", "row 121", "gap"]),
        ("nan", ["nan.csv", "column 'force_b_N'", "row 42"]),
    ],
)
def test_identify_command_names_a_bad_csv_in_one_line(tmp_path, capsys, kind, needles):
    from leakgym.identify.cli import main

    assert main(["--recordings", str(_bad_csv(tmp_path, kind)), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for needle in needles:
        assert needle in err, err
    assert not (tmp_path / "out").exists()


def test_the_shipped_example_resolves_from_any_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = resolve_example("examples/recording_example.csv")
    assert path == example_path("recording_example.csv") and path.is_file()
    assert path.stat().st_size < 200_000
    assert path.read_text().startswith("# SIMULATED")
    with pytest.raises(FileNotFoundError, match="nope.csv"):
        example_path("nope.csv")
    assert str(resolve_example("other/missing.csv")) == "other/missing.csv"


def test_identification_refuses_recordings_without_taps_or_runs(tmp_path):
    from leakgym.config.checks import ConfigError
    from leakgym.identify.pipeline import identify

    t = np.arange(2000) / 1000.0
    quiet = Recording(time=t, force_a=np.zeros_like(t), force_b=np.zeros_like(t), speed=np.full(t.size, 0.3))
    with pytest.raises(ConfigError, match="no tap recording"):
        identify([quiet])


@pytest.mark.slow
def test_round_trip_through_csv_and_mat_recovers_the_drum_and_the_noise(tmp_path):
    from leakgym.identify.roundtrip import round_trip

    trip = round_trip(2, tmp_path, run_duration_s=8.0, detector=False)
    assert {p.suffix for p in tmp_path.iterdir()} == {".csv", ".mat"}
    # The drum's modes and sensor angle are always identified; their intervals hold the truth.
    for name in ("wn1", "zeta1", "wn2", "zeta2", "sensor_b_angle_deg"):
        assert trip.covered[name] is True, (name, trip.truth[name], trip.identification.drum.estimates[name])
    est = trip.identification.noise.estimates
    assert est["sensor_noise_std"].identified
    assert est["sensor_noise_std"].value == pytest.approx(trip.truth["sensor_noise_std"], rel=0.03)
    # The roughness level, corrected for the sensor's small-signal gain, within 10 %.
    assert est["roughness_std_at_ref"].value == pytest.approx(trip.truth["roughness_std_at_ref"], rel=0.1)
    assert est["vibration_hz_per_speed"].value == pytest.approx(trip.truth["vibration_hz_per_speed"], abs=0.5)
    overlay = trip.identification.overlay()
    drum = base_simulator(**overlay).drum
    assert drum.natural_frequencies[0] == pytest.approx(trip.identification.drum.estimates["wn1"].value, rel=1e-9)
    assert math.degrees(drum.sensor_angles_rad[1]) == pytest.approx(
        trip.identification.drum.estimates["sensor_b_angle_deg"].value, rel=1e-9
    )


def test_detector_loss_compares_both_calibrations_on_the_same_traces():
    from leakgym.identify.roundtrip import detector_loss

    truth = base_simulator()
    noisier = dataclasses.replace(
        truth, noise=dataclasses.replace(truth.noise, sensor_noise_std=3.0 * truth.noise.sensor_noise_std)
    )
    same = detector_loss(truth, truth, np.random.default_rng(0), speeds=(0.3,), robots_per_speed=3)
    assert same["detection_loss"] == 0.0 and same["exceedance_ratio"] == pytest.approx(1.0)
    assert same["leaks"] == 3 and 0.0 < same["km"] < 0.02
    # A detector that believes in 3x the white noise is deafer: it never detects more.
    worse = detector_loss(truth, noisier, np.random.default_rng(0), speeds=(0.3,), robots_per_speed=3)
    assert worse["identified"]["detection_rate"] <= worse["true"]["detection_rate"]
    assert worse["identified"]["exceedance"] <= worse["true"]["exceedance"]


def test_a_log_parameter_interval_past_float_range_is_unbounded_not_an_error():
    import math

    from leakgym.identify.noise import _exp_or_inf

    assert _exp_or_inf(1000.0) == math.inf
    assert _exp_or_inf(2.0) == math.exp(2.0)


def test_the_expected_welch_density_of_a_random_walk_matches_simulated_walks():
    from scipy.signal import welch

    from leakgym.identify.noise import random_walk_welch

    n, rate = 256, 1000.0
    expected = random_walk_welch(n, rate)
    rng = np.random.default_rng(1)
    walks = np.cumsum(rng.standard_normal((3 * n, 4000)), axis=0)  # each column one walk
    _, p = welch(walks, fs=rate, window="hann", nperseg=n, noverlap=n // 2, detrend="linear", axis=0)
    measured = p.mean(axis=1)
    bins = slice(2, n // 2)
    # 4000 walks x 5 segments: each bin's mean within a few percent of its expectation.
    assert np.allclose(measured[bins], expected[bins], rtol=0.06)
    # The walk's own spectrum 2 T_s / |1 - z|^2 is not what Welch sees at the lowest bins.
    f = np.arange(1, n // 2 + 1) * rate / n
    ideal = np.concatenate([[np.inf], 2.0 / rate / np.abs(1.0 - np.exp(-2j * np.pi * f / rate)) ** 2])
    assert abs(expected[2] / ideal[2] - 1.0) > 0.1
    assert expected[n // 4] / ideal[n // 4] == pytest.approx(1.0, rel=0.05)


def test_a_short_ringing_in_a_long_noisy_tap_still_starts_the_drum_fit_near_its_mode():
    from leakgym.identify.drum import Tap, second_order_estimates
    from leakgym.physics import linear
    from leakgym.physics.drum_params import DrumParams

    drum = DrumParams.paper()
    c = linear.output_rows(drum.sensor_stiffness * drum.sensor_radius, drum.sensor_angles_rad)[:, [0, 2]]
    t = np.arange(500) / 1000.0
    rng = np.random.default_rng(3)
    taps = []
    for axis, (wn, zeta) in enumerate(((170.0, 0.12), (120.0, 0.12))):
        ring = 0.002 * np.exp(-zeta * wn * t) * np.sin(wn * math.sqrt(1 - zeta**2) * t)
        axes = np.zeros((t.size, 2))
        axes[:, axis] = ring
        walk = np.cumsum(rng.standard_normal((t.size, 2)), axis=0) * 1e-4  # drift dominates the long tail
        y = axes @ c.T + walk + 2e-3 * rng.standard_normal((t.size, 2))
        taps.append(Tap(t=t, y=y, onset=0.0, noise_std=2e-3, source=f"tap {axis}"))
    first = second_order_estimates(taps, drum)
    assert first["wn1"] == pytest.approx(170.0, rel=0.03)
    assert first["wn2"] == pytest.approx(120.0, rel=0.03)


@pytest.mark.slow
def test_the_taps_identify_the_fsr_hysteresis_fraction():
    from leakgym.identify.drum import fit_drum
    from leakgym.identify.synthetic import HiddenParams, simulate_taps

    base = base_simulator()
    estimates = {}
    for fraction in (0.05, 0.2):
        sensor = dataclasses.replace(base.sensor, hysteresis_fraction=fraction)
        hidden = HiddenParams(dataclasses.replace(base, sensor=sensor))
        taps = simulate_taps(hidden, np.random.default_rng(4))
        fit = fit_drum(taps, base=base.drum, sensor=base.sensor, fit_hysteresis=True)  # starts from 0.1
        estimates[fraction] = fit.estimates["hysteresis_fraction"]
        assert fit.sensor.hysteresis_fraction == estimates[fraction].value
    for fraction, est in estimates.items():
        assert est.identified and abs(est.value - fraction) < 0.04, (fraction, est)
    assert estimates[0.05].value < estimates[0.2].value
