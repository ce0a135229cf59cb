"""MatchedFilterDetector: protocol, templates, noise-free accuracy, false alarms, detection."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from leakgym.angles import angle_error
from leakgym.detectors.protocol import DetectorOutput, LeakDetector, check_detector
from leakgym.detectors.matched_filter import MatchedFilterDetector
from leakgym.detectors.scan import TraceScan, scan_trace
from leakgym.detectors.calibration import fit_exponential_tail, simulate_leak_free
from leakgym.detectors.bank_calibration import call_windows as _call_windows
from leakgym.detectors.response import event_responses
from leakgym.physics.contact import FEATURE_LEAK
from leakgym.physics.model_params import NoiseParams, SensorParams
from leakgym.scenario import BAR, ScenarioParams, feature_row
from leakgym.simulator import BatchSimulator, SimulatorParams
from leakgym.config.checks import ConfigError

ONE_LEAK = ScenarioParams(leak_count_range=(1, 1), joints=False, deposits=False)
NOISY = SimulatorParams(scenario=ONE_LEAK)
QUIET = SimulatorParams(
    noise=NoiseParams.off(),
    sensor=SensorParams(fsr_effects=False),
    scenario=dataclasses.replace(ONE_LEAK, drum_variation=0.0),
)
LEAK_AT = 3.0


@pytest.fixture(scope="module")
def noisy():
    return MatchedFilterDetector(NOISY)


def single_leak_passes(params, speed, phis, diameter, pressure, rng, run_up=0.6):
    """One robot per angle driving at constant ``speed`` across a leak at ``LEAK_AT``."""
    samples = int(round(2 * run_up / abs(speed) * 1000))
    samples -= samples % params.timing.samples_per_control_step
    sim = BatchSimulator(params, len(phis), samples_per_step=samples)
    for i, phi in enumerate(phis):
        base = params.sample_scenario(rng)
        features = np.zeros_like(base.features)
        features[0] = feature_row(
            FEATURE_LEAK,
            LEAK_AT,
            float(phi),
            diameter,
            pressure,
            params.contact.band_length,
            params.contact.approach_length,
        )
        scenario = dataclasses.replace(base, features=features, pressure=pressure)
        sim.load(i, scenario, position=LEAK_AT - math.copysign(run_up, speed), speed=speed)
    return sim.step(np.full(len(phis), speed / params.robot.max_speed))


def test_meets_protocol(noisy):
    check_detector(noisy)
    assert isinstance(noisy, LeakDetector)
    assert noisy.threshold > 0.0
    rng = np.random.default_rng(0)
    n, w = 37, noisy.window_samples
    speed = np.repeat(rng.uniform(-1.3, 1.3, (n, 1)), w, axis=1)
    speed[0] = 0.0  # standing still
    out = noisy.score_windows(0.02 * rng.standard_normal((n, w, 2)), speed, np.full(n, 2 * BAR))
    assert isinstance(out, DetectorOutput)
    for name, dtype in (("score", np.float64), ("phi", np.float64), ("size", np.float64), ("lag", np.int64)):
        value = getattr(out, name)
        assert value.shape == (n,) and value.dtype == dtype, name
        assert np.all(np.isfinite(value)), name
    assert np.all((out.phi >= 0.0) & (out.phi < 2 * np.pi))
    assert np.all((out.lag >= 0) & (out.lag < w))
    assert np.all(out.score >= 0.0) and np.all(out.size >= 0.0)
    assert out.score[0] == 0.0  # no score while (nearly) standing
    empty = noisy.score_windows(np.zeros((0, w, 2)), np.zeros((0, w)), np.zeros(0))
    assert empty.score.shape == (0,) and empty.lag.dtype == np.int64


def test_templates_match_simulated_passes():
    """y = c1 g1 + c2 g2 (Eq. 19-23, 7) reproduces the nonlinear simulation of a leak."""
    rng = np.random.default_rng(1)
    r = QUIET.drum.membrane_radius
    for speed in (0.2, 1.0, -0.5):
        phi = 2.0
        out = single_leak_passes(QUIET, speed, [phi], 2e-3, 2 * BAR, rng)
        y, position, fz = out.forces[0], out.kinematics[0, :, 0], out.truth[0, :, 0]
        k0 = int(np.argmin(np.abs(position - LEAK_AT)))
        half = 150
        g = event_responses(QUIET.drum, QUIET.contact, QUIET.timing.sample_period_s, np.array([abs(speed)]), half)[
            0
        ] * math.copysign(1.0, speed)
        a = np.abs(fz).max()
        predicted = -a * r * math.sin(phi) * g[..., 0] + a * r * math.cos(phi) * g[..., 1]
        measured = y[k0 - half : k0 + half + 1]
        assert np.abs(measured - predicted).max() < 0.01 * np.abs(measured).max()


@pytest.mark.parametrize("speed", [0.15, 0.5, 1.1, -0.5])
def test_noise_free_leak_angle_position_and_size(noisy, speed):
    """Noise-free passes, scored by the default detector (calibrated on noisy pipe: without
    noise its estimates do not depend on the noise model)."""
    phis = np.arange(8) * np.pi / 4 + 0.3
    out = single_leak_passes(QUIET, speed, phis, 2e-3, 3 * BAR, np.random.default_rng(2))
    for i, phi in enumerate(phis):
        scan = scan_trace(noisy, out.forces[i], out.kinematics[i, :, 1], 3 * BAR)
        k = int(np.argmax(scan.score))
        assert scan.score[k] > noisy.threshold
        assert np.degrees(angle_error(scan.phi[k], phi)) < 3.0
        assert abs(out.kinematics[i, scan.event[k], 0] - LEAK_AT) < 0.01
        peak = np.abs(out.truth[i, :, 0]).max()
        assert scan.size[k] == pytest.approx(peak, rel=0.1)
        # One alarm per pass.
        assert scan.alarms(noisy.threshold).size == 1


def test_reversing_flips_the_template_not_the_angle(noisy):
    """The same leak passed backwards: friction flips, and phi is still right."""
    phis = [1.0, 4.0]
    rng = np.random.default_rng(3)
    forward = single_leak_passes(QUIET, 0.4, phis, 2e-3, 3 * BAR, rng)
    backward = single_leak_passes(QUIET, -0.4, phis, 2e-3, 3 * BAR, rng)
    for out in (forward, backward):
        for i, phi in enumerate(phis):
            scan = scan_trace(noisy, out.forces[i], out.kinematics[i, :, 1], 3 * BAR)
            assert np.degrees(angle_error(scan.phi[np.argmax(scan.score)], phi)) < 3.0
    # Read as if travelling forwards, the reversed pass points the other way.
    scan = scan_trace(noisy, backward.forces[0], -backward.kinematics[0, :, 1], 3 * BAR)
    assert np.degrees(angle_error(scan.phi[np.argmax(scan.score)], phis[0] + np.pi)) < 3.0


def test_noise_free_calibration_falls_back_on_the_noise_floor():
    """With every noise source off the calibration still has the white ``noise_floor``."""
    detector = MatchedFilterDetector(QUIET, speed_bins=6, calibration_samples=5_000)
    assert np.isfinite(detector.threshold)
    assert all(tail.scale > 0.5 for tail in detector.bank.tails)
    out = single_leak_passes(QUIET, 0.6, [2.5], 2e-3, 2 * BAR, np.random.default_rng(8))
    scan = scan_trace(detector, out.forces[0], out.kinematics[0, :, 1], 2 * BAR)
    k = int(np.argmax(scan.score))
    assert scan.score[k] > detector.threshold
    assert np.degrees(angle_error(scan.phi[k], 2.5)) < 3.0
    quiet_pipe = simulate_leak_free(QUIET, np.array([0.6]), 5_000, np.random.default_rng(9))
    assert scan_trace(detector, quiet_pipe[0], np.full(5_000, 0.6), 2 * BAR).score.max() == 0.0


def leak_free_rate(detector, speeds, samples, rng):
    """Calls at or above threshold per km on leak-free noisy pipe."""
    traces = simulate_leak_free(NOISY, speeds, samples, rng)
    w = detector.window_samples
    hits = 0
    for trace, v in zip(traces, speeds):
        y = _call_windows(trace[None], w, NOISY.timing.samples_per_control_step).reshape(-1, w, 2)
        out = detector.score_windows(y, np.full(y.shape[:2], v), np.full(y.shape[0], 2 * BAR))
        hits += int(np.sum(out.score >= detector.threshold))
    km = np.sum(np.abs(speeds)) * samples * NOISY.timing.sample_period_s / 1000.0
    return hits / km


def test_false_alarm_rate_near_target():
    """Independent leak-free pipe at speeds between the bins' centres: the measured rate is
    within a factor 3 of the target in the empirical body, and between a fifth and three times
    it in the extrapolated tail."""
    rng = np.random.default_rng(4)
    body = MatchedFilterDetector(NOISY, false_alarms_per_km=300.0)
    speeds = np.array([0.23, -0.23, 0.31, 0.31, 0.66, -0.66, 0.97, 0.97])
    rate = leak_free_rate(body, speeds, 50_000, rng)
    assert 100.0 < rate < 900.0, rate
    tail = MatchedFilterDetector(NOISY, false_alarms_per_km=10.0)
    rate = leak_free_rate(tail, np.array([0.9, 1.0, -1.05, 1.2]), 500_000, rng)
    assert 10.0 / 5 < rate < 30.0, rate  # the exponential tail errs on the safe side


def test_detects_3mm_leak_at_3_bar(noisy):
    rng = np.random.default_rng(5)
    phis = rng.uniform(0.0, 2 * np.pi, 10)
    out = single_leak_passes(NOISY, 0.5, phis, 3e-3, 3 * BAR, rng)
    for i, phi in enumerate(phis):
        scan = scan_trace(noisy, out.forces[i], out.kinematics[i, :, 1], 3 * BAR)
        alarms = scan.alarms(noisy.threshold)
        where = out.kinematics[i, scan.event[alarms], 0]
        near = alarms[np.abs(where - LEAK_AT) < 0.05]
        assert near.size >= 1, f"leak at phi={phi:.2f} missed"
        best = near[np.argmax(scan.score[near])]
        assert np.degrees(angle_error(scan.phi[best], phi)) < 10.0


def test_large_leak_that_clips_the_sensors_keeps_its_angle(noisy):
    """An 8 mm hole at 3 bar tilts the drum by about 25 degrees and drives both FSRs below
    their preload (compression-only readings) for much of the pass: the censored refit still
    finds phi, and the size within a factor 2 (it errs high at low speed, where most of the
    pulse is clipped)."""
    rng = np.random.default_rng(7)
    phis = rng.uniform(0.0, 2 * np.pi, 6)
    errors = []
    for speed in (0.25, 0.9):
        out = single_leak_passes(NOISY, speed, phis, 8e-3, 3 * BAR, rng)
        assert np.any(out.forces <= -NOISY.sensor.preload)
        for i, phi in enumerate(phis):
            scan = scan_trace(noisy, out.forces[i], out.kinematics[i, :, 1], 3 * BAR)
            k = int(np.argmax(scan.score))
            assert abs(out.kinematics[i, scan.event[k], 0] - LEAK_AT) < 0.05
            errors.append(np.degrees(angle_error(scan.phi[k], phi)))
            assert 0.7 < scan.size[k] / np.abs(out.truth[i, :, 0]).max() < 2.0
    assert max(errors) < 20.0 and np.median(errors) < 8.0, errors


def test_threshold_follows_target_and_calibration_is_cached(noisy):
    other = MatchedFilterDetector(NOISY, false_alarms_per_km=10.0)
    assert other.bank is noisy.bank
    assert other.threshold == pytest.approx(noisy.threshold - math.log(10.0))


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(window_samples=16), "window_samples"),
        (dict(window_samples=128.0), "window_samples"),
        (dict(false_alarms_per_km=0.0), "false_alarms_per_km"),
        (dict(false_alarms_per_km=1e9), "false_alarms_per_km"),
        (dict(false_alarms_per_km=float("nan")), "false_alarms_per_km"),
        (dict(speed_bins=0), "speed_bins"),
        (dict(min_speed=-0.1), "min_speed"),
        (dict(min_speed=5.0), "min_speed"),
        (dict(lag_margin=-1), "lag_margin"),
        (dict(nominal_diameter_mm=0.0), "nominal_diameter_mm"),
        (dict(noise_floor=0.0), "noise_floor"),
        (dict(calibration_samples=10), "calibration_samples"),
        (dict(calibration_seed=-3), "calibration_seed"),
        (dict(tail_fraction=0.7), "tail_fraction"),
        (dict(params="default"), "params"),
    ],
)
def test_bad_constructor_input_names_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        MatchedFilterDetector(**kwargs)


def test_bad_window_input_names_the_argument(noisy):
    w = noisy.window_samples
    good = (np.zeros((2, w, 2)), np.ones((2, w)), np.ones(2))
    for index, bad, name in (
        (0, np.zeros((2, w, 3)), "forces"),
        (1, np.ones((2, w + 1)), "speed"),
        (2, np.ones(3), "pressure"),
        (1, np.full((2, w), np.nan), "speed"),
        (2, -np.ones(2), "pressure"),
    ):
        args = list(good)
        args[index] = bad
        with pytest.raises(ValueError, match=name):
            noisy.score_windows(*args)


def test_exponential_tail_extrapolates():
    rng = np.random.default_rng(6)
    values = rng.exponential(2.0, 20_000)
    tail = fit_exponential_tail(values, 0.05)
    assert tail.scale == pytest.approx(2.0, rel=0.1)
    # -ln S(t) = t / 2 for an exponential of scale 2, far beyond the sample too.
    assert tail.neg_log_survival(np.array([30.0]))[0] == pytest.approx(15.0, rel=0.1)
    assert tail.quantile(15.0) == pytest.approx(30.0, rel=0.1)
    assert tail.neg_log_survival(np.array([-1.0]))[0] == 0.0


def test_trace_scan_alarms_take_each_runs_peak():
    score = np.array([0.0, 2.0, 5.0, 3.0, 0.0, 4.0, 0.5, 6.0])
    scan = TraceScan(end=np.arange(8), event=np.arange(8), score=score, phi=np.zeros(8), size=np.zeros(8))
    assert scan.alarms(1.0).tolist() == [2, 5, 7]


def test_the_bank_does_not_depend_on_the_blas_thread_count():
    # Multi-threaded BLAS rounds its solves differently; the calibration pins BLAS to one thread
    # so that every score downstream is the same on any machine and with any thread setting.
    from threadpoolctl import threadpool_limits

    from leakgym.detectors.bank_calibration import calibrate_bank

    banks = []
    for threads in (1, 2):
        calibrate_bank.cache_clear()
        with threadpool_limits(limits=threads, user_api="blas"):
            banks.append(MatchedFilterDetector(NOISY, calibration_samples=20_000).bank)
    calibrate_bank.cache_clear()

    def leaves(value):  # every number of a bank, in order (arrays, tuples, nested dataclasses)
        if dataclasses.is_dataclass(value):
            return [x for f in dataclasses.fields(value) for x in leaves(getattr(value, f.name))]
        if isinstance(value, (tuple, list)):
            return [x for v in value for x in leaves(v)]
        return [np.asarray(value)] if value is not None else []

    a, b = leaves(banks[0]), leaves(banks[1])
    assert len(a) == len(b) > 20
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def test_the_compiled_window_scan_gives_numpys_reductions():
    """The input check's compiled pass (integer keys of the floats) against NumPy's min and
    max: random magnitudes, signed zeros, one-signed batches, and non-finite values, which
    its status word flags as NumPy's tests do (and pressures not finite or negative)."""
    from leakgym.detectors import inputs

    rng = np.random.default_rng(3)
    for trial in range(120):
        n, w = int(rng.integers(1, 30)), int(rng.integers(1, 40))
        forces = rng.standard_normal((n, w, 2)) * 10.0 ** float(rng.integers(-300, 300))
        speed = rng.standard_normal((n, w)) * 10.0 ** float(rng.integers(-300, 300))
        pressure = rng.uniform(0.0, 6e5, n)
        if trial % 3 == 0:
            forces[rng.random(forces.shape) < 0.3] = 0.0
            speed[rng.random(speed.shape) < 0.3] = -0.0
            pressure[rng.random(n) < 0.3] = -0.0
        if trial % 4 == 1:
            forces = -np.abs(forces) if trial % 8 == 1 else np.abs(forces)
        scan, status = inputs._scan_windows(forces, speed, pressure)
        assert status == 0
        assert (scan[0], scan[1]) == (forces.min(), forces.max())
        np.testing.assert_array_equal(scan[2 : 2 + n].view(np.int64), np.abs(speed).max(axis=1).view(np.int64))
        np.testing.assert_array_equal(scan[2 + n :].view(np.int64), np.abs(speed).min(axis=1).view(np.int64))
        for bad in (np.nan, -np.nan, np.inf, -np.inf):
            spoiled = forces.copy()
            spoiled.flat[rng.integers(spoiled.size)] = bad
            scan, status = inputs._scan_windows(spoiled, speed, pressure)
            assert status == inputs.FORCES_NOT_FINITE and not np.isfinite(scan[:2]).all()
            spoiled = speed.copy()
            spoiled.flat[rng.integers(spoiled.size)] = bad
            scan, status = inputs._scan_windows(forces, spoiled, pressure)
            assert status == inputs.SPEED_NOT_FINITE and not np.isfinite(scan[2 : 2 + n]).all()
            spoiled = pressure.copy()
            spoiled[rng.integers(n)] = bad
            assert inputs._scan_windows(forces, speed, spoiled)[1] == inputs.PRESSURE_NOT_FINITE
        spoiled = pressure.copy()
        spoiled[rng.integers(n)] = -1e-300
        assert inputs._scan_windows(forces, speed, spoiled)[1] == inputs.PRESSURE_NEGATIVE


def _active_set_every_pass(y, clipped, low, templates, lags, iterations):
    """The censored active-set refit with all its passes (no stop at a fixed point)."""
    from leakgym.detectors.censored import ridge_solve

    d, k, _ = templates.shape
    design = np.zeros((k, d, 4))
    design[..., :2] = templates.transpose(1, 0, 2)
    design[:, 0::2, 2] = design[:, 1::2, 3] = 1.0
    high = clipped & ~low
    active = np.broadcast_to(~clipped, (k, d))
    for _ in range(iterations):
        weighted = design * active[..., None]
        beta = ridge_solve(np.swapaxes(weighted, 1, 2) @ design, np.swapaxes(weighted, 1, 2) @ y)
        fit = np.einsum("kri,ki->kr", design, beta)
        active = ~clipped | (low & (fit > y)) | (high & (fit < y))
    r = y - fit
    r = np.where(low, np.minimum(r, 0.0), np.where(high, np.maximum(r, 0.0), r))
    best = int(np.argmin(np.einsum("kr,kr->k", r, r)))
    return beta[best, :2], lags[best]


def test_the_censored_refit_stops_at_a_fixed_point_with_the_same_bits(noisy):
    """Clipped windows of 8 mm passes: the refit that stops once the binding set repeats
    gives the bits of all passes, so does the refit of all windows at once, and templates
    rebuilt after leaving the cache are the same."""
    from leakgym.detectors import censored

    bank = noisy.bank
    rng = np.random.default_rng(11)
    out = single_leak_passes(NOISY, 0.5, rng.uniform(0.0, 2 * np.pi, 4), 8e-3, 3 * BAR, rng)
    w = noisy.window_samples
    stacks, refs = [], []
    for i in range(out.forces.shape[0]):
        for end in range(w, out.forces.shape[1], 7):
            y = out.forces[i, end - w : end].reshape(-1)
            clipped = (y <= bank.clip[0]) | (y >= bank.clip[1])
            if not clipped.any():
                continue
            b = int(bank.bin_of(np.abs(out.kinematics[i, end - w : end, 1].mean(keepdims=True)))[0])
            g, _ = censored.shifted_templates(bank, b)
            m = g.shape[1] * g.shape[2]
            pick = rng.choice(m, 4, replace=False)
            args = (y, clipped, clipped & (y <= bank.clip[0]), g.reshape(2 * w, m, 2)[:, pick], pick, 4)
            c, lag = censored.active_set(*args)
            c_ref, lag_ref = _active_set_every_pass(*args)
            np.testing.assert_array_equal(c.view(np.int64), c_ref.view(np.int64))
            assert lag == lag_ref
            stacks.append(args[:5])
            refs.append((c_ref, lag_ref))
    assert len(stacks) > 20
    for rows in (slice(None), slice(3, 4), slice(None, None, 3)):
        c, lag = censored.active_sets(*(np.stack(a) for a in zip(*stacks[rows])), 4)
        np.testing.assert_array_equal(c.view(np.int64), np.stack([r[0] for r in refs[rows]]).view(np.int64))
        np.testing.assert_array_equal(lag, [r[1] for r in refs[rows]])
    kept = bank.__dict__["_shifted_cache"]
    b = next(iter(kept))
    g, gg = kept.pop(b)
    g2, gg2 = censored.shifted_templates(bank, b)
    np.testing.assert_array_equal(g, g2)
    np.testing.assert_array_equal(gg, gg2)


def test_the_clipped_windows_are_those_of_the_readings_mask(noisy):
    """``clipped_rows`` (one compiled pass) against the (N, 2W) mask of ``clipped``."""
    bank = noisy.bank
    rng = np.random.default_rng(5)
    y = rng.uniform(bank.clip[0] + 1e-9, bank.clip[1] - 1e-9, (40, 2 * noisy.window_samples))
    assert bank.clipped_rows(y) is None and bank.clipped(y) is None
    y[3, 7], y[8, 0], y[9, -1], y[20, 11] = (
        bank.clip[0],
        bank.clip[1],
        bank.clip[0] - 5.0,
        np.nextafter(bank.clip[1], np.inf),
    )
    y[30, 5] = np.nextafter(bank.clip[0], np.inf)  # just inside: not clipped
    rows = bank.clipped_rows(y)
    np.testing.assert_array_equal(rows, bank.clipped(y).any(axis=1))
    np.testing.assert_array_equal(np.flatnonzero(rows), [3, 8, 9, 20])
    np.testing.assert_array_equal(bank.clip_mask(y), bank.clipped(y))


def test_a_windows_outputs_do_not_depend_on_the_rest_of_its_batch_beyond_rounding():
    """Scoring a batch in two parts gives each window the outputs of the whole batch, up to
    rounding: the speed bins' matrix products round differently with the number of rows
    that share them (docs/reproducibility.md), and nothing else couples windows. Windows
    from a v1 vector env driven at random speeds, so many bins, clipped and strong windows
    occur."""
    from leakgym.envs.vector import PipeInspectionVectorEnv

    n = 256
    env = PipeInspectionVectorEnv(
        n, version="v1", scenario={"leak_count_range": [2, 4], "leak_diameter_mm_range": [1.0, 8.0]}
    )
    env.reset(seed=3)
    core, rng = env.core, np.random.default_rng(4)
    window = core.det_window
    strong = 0
    for step in range(120):
        env.step(rng.uniform(0.1, 1.0, (n, 1)).astype(np.float32))
        if step % 8:
            continue
        forces, speed = core.state.forces[:, -window:], core.state.speeds[:, -window:]
        whole = core.detector.score_windows(forces, speed, core.sim.pressure)
        cut = int(rng.integers(1, n))
        parts = [
            core.detector.score_windows(forces[s], speed[s], core.sim.pressure[s])
            for s in (slice(None, cut), slice(cut, None))
        ]
        for name in ("score", "phi", "size", "lag"):
            joined = np.concatenate([getattr(p, name) for p in parts])
            np.testing.assert_allclose(joined, getattr(whole, name), rtol=1e-12, atol=1e-12, err_msg=name)
        strong += int(np.count_nonzero(whole.score >= core.detector.threshold))
    assert strong > 0  # the refit of strong windows was exercised


def _numpy_band_scores(detector, forces, speed, pressure):
    """The window scoring of :meth:`MatchedFilterDetector.analyse` in NumPy calls: the
    reference of the compiled passes (speed bin, band statistic, normalisation, score)."""
    from leakgym.detectors.inputs import check_window_batch

    forces, speed, _ = check_window_batch(detector.window_samples, forces, speed, pressure)
    bank, n = detector.bank, forces.shape[0]
    abs_speed = np.abs(speed.mean(axis=1))
    bins = bank.bin_of(abs_speed)
    y = forces.reshape(n, -1)
    raw, c, best = bank.statistics(y, bins)
    stat = bank.normalise(raw, np.abs(speed).max(axis=1), bins)
    travel = np.log(np.clip(abs_speed, bank.edges[0], bank.edges[-1]) / bank.edges[-1])
    score = np.maximum(bank.neg_log_survival(stat, bins) + travel, 0.0)
    score[np.abs(speed).min(axis=1) < detector.standstill_speed] = 0.0
    clipped = bank.clipped_rows(y)
    strong = score >= detector.threshold
    if clipped is not None:
        strong |= clipped
    return dict(bins=bins, stat=stat, c=c, lag=bank.lag_start[bins] + best, score=score, strong=strong)


def test_the_compiled_window_scoring_has_the_bits_of_numpys(noisy):
    """``speed_bins`` and ``band_scores`` (compiled passes around the product) against the
    NumPy calls they replace, bit for bit: leak passes at several speeds (strong windows),
    reversed, nearly standing and clipped windows, mixed speed bins, windows whose speeds
    are a strided view, and batches of 1 to 70 rows with both product modes."""
    from leakgym.detectors.inputs import check_and_scan_windows

    rng = np.random.default_rng(11)
    w = noisy.window_samples
    pool_f, pool_v = [], []
    for speed in (0.15, 0.5, 1.1):
        out = single_leak_passes(NOISY, speed, np.linspace(0, 2 * np.pi, 4, endpoint=False), 3e-3, 3 * BAR, rng)
        for end in range(w, out.forces.shape[1], 37):
            pool_f.append(out.forces[:, end - w : end])
            pool_v.append(out.kinematics[:, end - w : end, 1])
    pool_f, pool_v = np.concatenate(pool_f), np.concatenate(pool_v)
    checked = strong = clipped = 0
    for trial in range(60):
        n = int(rng.choice([1, 2, 3, 4, 5, 7, 8, 63, 64, 65, 70]))
        rows = rng.integers(0, len(pool_f), n)
        forces, speed = pool_f[rows].copy(), pool_v[rows].copy()
        if trial % 4 == 1:
            speed = -speed
        if trial % 5 == 2:
            speed[: n // 2 + 1] *= rng.uniform(0.0, 0.2, (n // 2 + 1, 1))
        if trial % 6 == 3:
            forces *= rng.uniform(1.0, 30.0, (n, 1, 1))
        if trial % 7 == 4:
            padded = np.zeros((n, w + 9))
            padded[:, 4:-5] = speed
            speed = padded[:, 4:-5]  # rows of unit stride inside a larger array
        pressure = np.full(n, 3 * BAR)
        for invariant in (False, True):
            det = dataclasses.replace(noisy.bank, batch_invariant=invariant)
            ref = _numpy_band_scores(_with_bank(noisy, det), forces, speed, pressure)
            f, v, _, force_range, abs_max, abs_min = check_and_scan_windows(w, forces, speed, pressure)
            bins, _, uniform, logs = det.speed_bins(v, abs_max)
            stat, c, lag, score, clip_rows, strong_rows, count = det.band_scores(
                f.reshape(n, -1), bins, uniform, logs, abs_min, noisy.standstill_speed, force_range, noisy.threshold
            )
            assert uniform == (ref["bins"].min() == ref["bins"].max())
            for name, value in (("bins", bins), ("stat", stat), ("c", c), ("lag", lag), ("score", score)):
                assert value.dtype == ref[name].dtype and value.tobytes() == ref[name].tobytes(), name
            np.testing.assert_array_equal(strong_rows, ref["strong"])
            assert count == int(ref["strong"].sum())
            checked += n
            strong += count
            clipped += 0 if clip_rows is None else int(clip_rows.sum())
    assert checked > 1000 and strong > 20 and clipped > 5


def _with_bank(detector, bank):
    """A shallow copy of ``detector`` scoring with ``bank``."""
    other = object.__new__(type(detector))
    other.__dict__.update(detector.__dict__)
    other.bank = bank
    return other
