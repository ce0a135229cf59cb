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
