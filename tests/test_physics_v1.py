"""The v1 physical envelope, each effect against an analytic case.

End stop, presliding friction (a stopped robot stays deflected), FSR hysteresis and its
curve, the spatial roughness field at two speeds, the dwell seal law, leaks at joints, the
per-section draws, and v1's single-env/vector-env equivalence.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from leakgym.envs.config import build_config
from leakgym.physics import contact, kernel_columns
from leakgym.physics.contact import FEATURE_LEAK, dwell_seal_efficiency, leak_suction_area
from leakgym.physics.envelope import contact_fraction, end_stop_torque, slack_spring_torque
from leakgym.physics.model_params import NoiseParams
from leakgym.physics.noise import fsr_curve, fsr_reading_v1, hysteresis_update
from leakgym.scenario import Scenario, feature_row
from leakgym.simulator import BatchSimulator

from conftest import SMALL, EnergyDetector

V1 = build_config(version="v1").simulator
V0 = build_config(version="v0").simulator


def quiet(params, **contact_changes):
    """``params`` with every noise source off, the drum spread off and contact changes."""
    return dataclasses.replace(
        params,
        noise=NoiseParams.off(),
        contact=dataclasses.replace(params.contact, **contact_changes),
        scenario=dataclasses.replace(params.scenario, drum_variation=0.0),
    )


def stop_on_leak(params, diameter, pressure, mu=None, wait_s=1.0, speed=0.2):
    """Drive at ``speed`` onto a leak at phi = 0 (x = 1 m), brake so the robot stops on it,
    wait ``wait_s``. Returns the simulator and the last step's output."""
    row = feature_row(
        FEATURE_LEAK, 1.0, 0.0, diameter, pressure, params.contact.band_length, params.contact.approach_length
    )
    section = None if mu is None else np.array([mu, 1.0, 1.0, 1.0])
    sc = Scenario(row[None], np.zeros(0), pressure, params.drum.lumped(), 1, 0.0, 5.0, section)
    sim = BatchSimulator(params, 1, samples_per_step=1)
    sim.load(0, sc, position=0.9, speed=speed)
    # Stopping distance of the speed loop from `speed` (first-order lag, tau): v tau.
    brake = 1.0 - speed * params.robot.speed_time_constant_s
    out = None
    while sim.position[0] < brake:
        out = sim.step(np.array([speed / params.robot.max_speed]))
    for _ in range(int(wait_s / params.timing.sample_period_s)):
        out = sim.step(np.array([0.0]))
    return sim, out


# -- end stop ------------------------------------------------------------------------------


def test_end_stop_torque_is_one_sided():
    stop = math.radians(6.0)
    assert end_stop_torque(0.5 * stop, 1.0, 0.0, 0.0, stop, 20.0, 0.02) == (0.0, 0.0)
    mx, my = end_stop_torque(0.6 * stop, 0.0, 0.8 * stop, 0.0, stop, 20.0, 0.0)
    # Past the stop by 0.0 (tilt = stop exactly: 0.6^2 + 0.8^2 = 1): no push.
    assert abs(mx) < 1e-12 and abs(my) < 1e-12
    mx, my = end_stop_torque(0.0, 0.0, 1.1 * stop, 0.0, stop, 20.0, 0.0)
    assert my == pytest.approx(-20.0 * 0.1 * stop) and mx == 0.0
    # Moving away fast: the damping would pull, but a contact cannot.
    assert end_stop_torque(0.0, 0.0, 1.01 * stop, -100.0, stop, 20.0, 0.02) == (0.0, 0.0)


def test_stop_holds_the_tilt():
    """A robot stopped on an 8 mm hole at 6 bar (47 deg of demand): the drum rests on the
    stop, at the tilt where springs and stop balance the held torque (Eq. 12 at rest)."""
    params = quiet(V1, membrane_detach=False, compression_only_springs=False)
    sim, out = stop_on_leak(params, 8e-3, 6e5, wait_s=2.0)
    fz = out.truth[0, -1, 0]
    drum, c = params.drum, params.contact
    stop = math.radians(c.end_stop_tilt_deg)
    assert fz * drum.membrane_radius / drum.k_cc > 5 * stop  # far past the stop without it
    # Leak at phi = 0: M_y = F_z R (Eq. 7) tilts psi; the spring torque is K_cc sin psi cos psi.
    want = brentq(
        lambda psi: (
            drum.k_cc * math.sin(psi) * math.cos(psi)
            + c.end_stop_stiffness * max(psi - stop, 0.0)
            - fz * drum.membrane_radius
        ),
        0.0,
        1.0,
    )
    theta, psi = sim.drum_state[0, 0], sim.drum_state[0, 2]
    assert abs(theta) < 1e-9
    assert psi == pytest.approx(want, rel=1e-6)
    assert psi > stop
    assert abs(sim.drum_state[0, 3]) < 1e-6  # at rest


# -- presliding friction -------------------------------------------------------------------


def test_stiction_holds_a_stopped_drum_deflected():
    """v1 (Dahl presliding) keeps the friction force when the robot stops: the drum stays at
    the static tilt of K sin psi cos psi = mu dp A R. v0's tanh(v / v_eps) lets it spring back."""
    diameter, pressure, mu = 2e-3, 2e5, 0.7
    params = quiet(V1, membrane_detach=False)
    sim, out = stop_on_leak(params, diameter, pressure, mu=mu)
    offset = sim.position[0] - 1.0
    c = params.contact
    area = leak_suction_area(offset, 0.0, diameter, c.band_length, c.approach_gain, c.approach_length)
    assert area == pytest.approx(math.pi * diameter**2 / 4, rel=1e-3)  # the hole is under the band
    fz = mu * pressure * area  # eta = 1 at rest, |q| = 1 after sliding
    assert out.truth[0, -1, 0] == pytest.approx(fz, rel=1e-9)
    drum = params.drum
    want = brentq(lambda psi: drum.k_cc * math.sin(psi) * math.cos(psi) - fz * drum.membrane_radius, 0.0, 0.5)
    assert math.degrees(want) > 1.0
    assert sim.drum_state[0, 2] == pytest.approx(want, rel=1e-6)
    # The held force is within the static limit, so the membrane does not slip.
    assert fz <= c.static_friction_ratio * mu * pressure * area
    v0_sim, v0_out = stop_on_leak(quiet(V0), diameter, pressure, wait_s=2.0)  # v -> 0 as exp(-t / 0.15 s)
    assert abs(v0_sim.drum_state[0, 2]) < 1e-3 * want
    assert abs(v0_out.truth[0, -1, 0]) < 1e-3 * fz


# -- compression-only springs and detachment ------------------------------------------------


def test_lifted_spring_loses_its_force_and_preload():
    """Tilt psi (theta = 0): springs at kappa with cos kappa > 0 extend by r sin psi cos kappa.
    Past the preload each such spring contributes -(P + f) at x_K = r cos psi cos kappa."""
    drum, preload = V1.drum, V1.sensor.preload
    springs = np.zeros(4 * drum.n_springs)
    for i, (kappa, r, k) in enumerate(zip(drum.spring_angles_rad, drum.spring_radii, drum.spring_stiffness)):
        springs[4 * i : 4 * i + 4] = (math.sin(kappa), math.cos(kappa), r, k)
    k, r = drum.spring_stiffness[0], drum.spring_radii[0]
    lift = math.asin(preload / (k * r * math.cos(math.pi / 4)))  # psi at which the extended pair lifts
    psi = 1.5 * lift
    st, ct, sp, cp = 0.0, 1.0, math.sin(psi), math.cos(psi)
    assert slack_spring_torque(st, ct, math.sin(0.9 * lift), math.cos(0.9 * lift), preload, springs, 4, 1.0) == (
        0.0,
        0.0,
    )
    mx, my = slack_spring_torque(st, ct, sp, cp, preload, springs, 4, 1.0)
    f = -k * r * sp * math.cos(math.pi / 4)  # z_K = -r s_psi c_kappa for the two springs at c_kappa > 0
    want_my = 2 * (-(preload + f)) * r * cp * math.cos(math.pi / 4)
    assert mx == pytest.approx(0.0, abs=1e-15)
    assert my == pytest.approx(want_my, rel=1e-12)
    assert my > 0  # the lifted springs no longer pull the drum back


def test_contact_fraction_is_a_c1_smoothstep():
    start, end = math.radians(3.0), math.radians(5.0)
    assert contact_fraction(start, start, end) == 1.0 and contact_fraction(end, start, end) == 0.0
    assert contact_fraction(0.5 * (start + end), start, end) == pytest.approx(0.5)
    eps = 1e-7
    for edge in (start, end):
        slope = (contact_fraction(edge + eps, start, end) - contact_fraction(edge - eps, start, end)) / (2 * eps)
        assert abs(slope) < 1e-3


# -- seal law --------------------------------------------------------------------------------


def test_dwell_seal_law():
    c = V1.contact
    tau_ref, p_ref = c.seal_time_constant_s, c.seal_pressure_ref_bar * 1e5
    # 2 mm at 2 bar and 0.5 m/s: dwell 4 ms, tau 2.5 ms.
    assert dwell_seal_efficiency(0.5, 2e-3, 2e5, tau_ref, p_ref, 1.0) == pytest.approx(1 - math.exp(-4e-3 / 2.5e-3))
    assert dwell_seal_efficiency(0.0, 2e-3, 2e5, tau_ref, p_ref, 1.0) == 1.0
    # Three times the pressure seals three times faster: the same as a third of the speed.
    assert dwell_seal_efficiency(0.9, 1e-3, 6e5, tau_ref, p_ref, 1.0) == pytest.approx(
        dwell_seal_efficiency(0.3, 1e-3, 2e5, tau_ref, p_ref, 1.0), rel=1e-12
    )


# -- FSR -------------------------------------------------------------------------------------


def _fsr_loop(forces, sensor, nonlinear, preload=2.0):
    """Untared readings of the v1 FSR for the total forces ``forces`` (hysteresis state
    starting at 0, the middle of the loop, as the kernel tares it)."""
    state, previous, out = 0.0, preload, []
    for total in forces:
        state = hysteresis_update(state, total, previous, sensor.hysteresis_log_scale, sensor.hysteresis_force_floor)
        previous = total
        reading, _ = fsr_reading_v1(
            total - preload, 0.0, 0.0, preload, 20.0, 0.0, sensor.hysteresis_fraction, state, 0.0, 10.0, 1.0, nonlinear
        )
        out.append(reading)
    return np.asarray(out)


@pytest.mark.parametrize("nonlinear", [0.0, 1.0])
def test_hysteresis_loop_has_the_stated_width(nonlinear):
    """A saturated loop (0.2 -> 20 -> 0.2 N, turning points a factor > 6 either side of the
    force read) is h c(F) wide: unloading reads c(F)(1 + h/2), loading c(F)(1 - h/2)."""
    sensor = V1.sensor
    h = sensor.hysteresis_fraction
    assert h == 0.10
    up = np.geomspace(0.2, 20.0, 4001)
    forces = np.concatenate([up, up[::-1]])
    reading = _fsr_loop(forces, sensor, nonlinear)
    at = int(np.argmin(np.abs(up - 2.5)))
    rising, falling = reading[at], reading[len(forces) - 1 - at]
    curve = fsr_curve(up[at], 2.0, 10.0, 1.0, nonlinear)
    assert falling - rising == pytest.approx(h * curve, rel=1e-2)
    assert rising == pytest.approx(curve * (1 - h / 2), rel=1e-3)
    # The reading is monotone in the force on each branch, turning points included (the
    # divider curve calibrated at 2 N reads 0 below about 0.35 N: the ADC floor).
    live = reading > 0
    rise, fall = np.diff(reading[: len(up)]), np.diff(reading[len(up) :])
    assert np.all(rise[live[1 : len(up)]] > 0) and np.all(fall[live[len(up) + 1 :]] < 0)
    # Rate independence: the same path sampled 10x more coarsely gives the same loop.
    coarse = _fsr_loop(forces[::10], sensor, nonlinear)
    np.testing.assert_allclose(coarse, reading[::10], rtol=2e-3)


def test_fsr_curve_is_the_voltage_divider_calibrated_at_the_preload():
    preload, half = 2.0, 10.0
    assert fsr_curve(preload, preload, half, 1.0, 1.0) == pytest.approx(preload)
    eps = 1e-5
    slope = (fsr_curve(preload + eps, preload, half, 1.0, 1.0) - fsr_curve(preload - eps, preload, half, 1.0, 1.0)) / (
        2 * eps
    )
    assert slope == pytest.approx(1.0, rel=1e-6)
    # Independently: V = F / (F + F_h) for n = 1, V'(P) = F_h / (P + F_h)^2.
    f = 8.0
    want = preload + (f / (f + half) - preload / (preload + half)) * (preload + half) ** 2 / half
    assert fsr_curve(f, preload, half, 1.0, 1.0) == pytest.approx(want, rel=1e-12)
    assert fsr_curve(f, preload, half, 1.0, 1.0) < f  # the divider compresses large forces
    assert fsr_curve(f, preload, half, 1.0, 0.0) == f


# -- spatial roughness -----------------------------------------------------------------------


def _roughness_field(speed, n=32, samples=6000):
    noise = dataclasses.replace(
        NoiseParams.off(),
        roughness=True,
        roughness_model="spatial",
        roughness_correlation_length=V1.noise.roughness_correlation_length,
    )
    params = dataclasses.replace(V1, noise=noise)
    sim = BatchSimulator(params, n, samples_per_step=1)
    rng = np.random.default_rng(7)
    for i in range(n):
        sc = Scenario(
            np.zeros((1, contact.FEATURE_COLUMNS)),
            np.zeros(0),
            2e5,
            params.drum.lumped(),
            int(rng.integers(2**62)),
            0.0,
            24.0,
        )
        sim.load(i, sc, position=0.1, speed=speed)
    field = np.empty((samples, n))
    command = np.full(n, speed / params.robot.max_speed)
    for j in range(samples):
        sim.step(command)
        field[j] = sim.robot_state[:, kernel_columns.R_ROUGH_X]
    return field


@pytest.mark.parametrize("speed", [0.1, 1.0])
def test_roughness_correlation_length_in_metres(speed):
    """The wall field's autocorrelation is exp(-ds / L) in the travelled distance ds, with
    the stated L, whatever the speed (so its correlation time is L / |v|)."""
    length = V1.noise.roughness_correlation_length
    field = _roughness_field(speed)[200:]
    field = field - field.mean(axis=0)
    ds = speed * V1.timing.sample_period_s
    lags = np.arange(1, int(round(2 * length / ds)) + 1)
    rho = np.array([np.mean(field[lag:] * field[:-lag]) for lag in lags]) / np.mean(field**2)
    assert np.mean(field**2) == pytest.approx(1.0, abs=0.08)  # unit-variance field
    fitted = -np.sum((lags * ds) ** 2) / np.sum(lags * ds * np.log(np.clip(rho, 1e-3, None)))
    assert fitted == pytest.approx(length, rel=0.12), fitted
    at_length = rho[int(round(length / ds)) - 1]
    assert at_length == pytest.approx(math.exp(-1.0), abs=0.06)


# -- scenarios ---------------------------------------------------------------------------------


def test_v1_sections_draw_mu_seal_and_gains_and_put_leaks_at_joints():
    rng = np.random.default_rng(0)
    mus, at, leaks, gains = [], 0, 0, []
    for _ in range(400):
        sc = V1.sample_scenario(rng)
        mus.append(sc.section[0])
        gains.extend(sc.section[2:])
        rows = sc.features
        joints = rows[rows[:, contact.COL_KIND] == contact.FEATURE_JOINT]
        for leak in sc.leaks:
            leaks += 1
            gap = np.abs(joints[:, contact.COL_POSITION] - leak[contact.COL_POSITION])
            j = int(np.argmin(gap))
            if gap[j] <= 0.5 * joints[j, contact.COL_SIZE]:
                at += 1
            else:
                assert gap[j] >= V1.scenario.min_feature_gap - 1e-12
        assert np.all((sc.leak_diameters >= 0.5e-3) & (sc.leak_diameters <= 3e-3))
        assert 2e5 <= sc.pressure <= 6e5
    mus = np.asarray(mus)
    assert mus.min() >= 0.3 and mus.max() <= 0.8 and mus.std() == pytest.approx(0.5 / math.sqrt(12), rel=0.15)
    # The combined FSR gain spread (drum 3 % and sensor 5.2 %) is about 6 %.
    assert math.hypot(V1.scenario.drum_variation, np.std(np.log(gains))) == pytest.approx(0.06, rel=0.15)
    assert at / leaks == pytest.approx(V1.scenario.leak_at_joint_fraction, abs=0.07)
    # v0 never places a leak at a joint and draws no section physics.
    sc = V0.sample_scenario(np.random.default_rng(0))
    assert sc.section is None


# -- envelope over sampled sections -------------------------------------------------------------


@pytest.mark.slow
def test_no_sampled_v1_section_leaves_the_envelope():
    """10^5 sampled v1 sections: every leak's static tilt (with the envelope) stays below the
    stop and the spring force at a sensor below the preload-plus-saturation range; a batch of
    sampled leak passes (with stops on the leak) stays within the stop plus its give."""
    from leakgym.physics import envelope_check as ec

    sample = ec.sample_leaks(V1, 100_000, np.random.default_rng(11))
    assert sample.diameter.size > 100_000
    demand = ec.static_tilt_demand(V1, sample)
    tilt = ec.static_tilt(V1, demand)
    c = V1.contact
    assert np.all(tilt <= math.radians(c.detach_end_deg) + 1e-9)
    assert np.all(tilt < math.radians(c.end_stop_tilt_deg))
    # Bisection check: the static tilt solves K tau = K tau_demand f(tau).
    frac = np.vectorize(contact_fraction)(tilt, math.radians(c.detach_start_deg), math.radians(c.detach_end_deg))
    np.testing.assert_allclose(tilt, demand * frac, atol=1e-9)
    assert np.all(ec.sensor_force_at(V1, tilt) + V1.sensor.preload < V1.sensor.saturation)
    # The demand itself: the leak distribution mostly stays in the linear regime.
    assert np.mean(np.degrees(demand) > 5.0) < 0.06
    assert np.median(np.degrees(demand)) == pytest.approx(0.75, abs=0.2)  # "a 1 deg tilt is a realistic leak"


def test_sampled_v1_passes_stay_within_the_stop():
    from benchmarks.physics_envelope import dynamic_figures

    figures = dynamic_figures("v1", 300, seed=3)
    stop = V1.contact.end_stop_tilt_deg
    assert figures["tilt_max_deg"] < stop + 0.5
    assert figures["sensor_force_max"] + V1.sensor.preload < V1.sensor.saturation
    assert figures["stopped_held_median_deg"] > 0.2  # stopped robots stay deflected


# -- equivalence ---------------------------------------------------------------------------------


def test_v1_vector_env_matches_single_envs():
    from gymnasium.vector import SyncVectorEnv

    from leakgym.envs.pipe_inspection import PipeInspectionEnv
    from leakgym.envs.vector import PipeInspectionVectorEnv

    n = 3
    kwargs = {**SMALL, "detector": EnergyDetector(), "version": "v1"}
    native = PipeInspectionVectorEnv(n, **kwargs)
    reference = SyncVectorEnv([lambda: PipeInspectionEnv(**kwargs) for _ in range(n)])
    obs_n, _ = native.reset(seed=42)
    obs_r, _ = reference.reset(seed=42)
    np.testing.assert_array_equal(obs_n, obs_r)
    rng = np.random.default_rng(5)
    for _ in range(250):
        a = np.clip(rng.normal(0.4, 0.6, size=(n, 1)), -1, 1).astype(np.float32)
        out_n, out_r = native.step(a), reference.step(a)
        for x, y in zip(out_n[:4], out_r[:4]):
            np.testing.assert_array_equal(x, y)
