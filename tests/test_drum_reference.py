"""The drum model against an independent per-spring reference of Eq. 3-13, and the kernel
against a tight-tolerance ODE solution of that reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from leakgym.physics import contact
from leakgym.physics.contact import FEATURE_COLUMNS, FEATURE_DEPOSIT
from leakgym.physics.drum import drum_derivatives, sensor_forces
from leakgym.physics.drum_params import DrumParams, LumpedDrum
from leakgym.physics.model_params import NoiseParams, SensorParams
from leakgym.scenario import Scenario, feature_row
from leakgym.simulator import BatchSimulator, SimulatorParams

# -- the reference: Eq. 3-13 as written, one spring at a time ------------------------------


def rot_x(a):
    return np.array([[1.0, 0.0, 0.0], [0.0, math.cos(a), -math.sin(a)], [0.0, math.sin(a), math.cos(a)]])


def rot_y(a):
    return np.array([[math.cos(a), 0.0, math.sin(a)], [0.0, 1.0, 0.0], [-math.sin(a), 0.0, math.cos(a)]])


def drot_x(a):
    return np.array([[0.0, 0.0, 0.0], [0.0, -math.sin(a), -math.cos(a)], [0.0, math.cos(a), -math.sin(a)]])


def drot_y(a):
    return np.array([[-math.sin(a), 0.0, math.cos(a)], [0.0, 0.0, 0.0], [-math.cos(a), 0.0, -math.sin(a)]])


def point_and_velocity(theta, theta_dot, psi, psi_dot, radius, kappa):
    """p_K = R(q) p'_K (Eq. 3-5) and its time derivative (Eq. 6) from the rotation matrices."""
    body = radius * np.array([math.cos(kappa), math.sin(kappa), 0.0])  # Eq. 4
    rotation = rot_y(psi) @ rot_x(theta)  # Eq. 3
    rotation_dot = drot_y(psi) @ rot_x(theta) * psi_dot + rot_y(psi) @ drot_x(theta) * theta_dot
    return rotation @ body, rotation_dot @ body


def reference_derivatives(state, torque, p: DrumParams) -> np.ndarray:
    """Eq. 12 with the spring (Eq. 8, 9) and dashpot (Eq. 10, 11) torques summed per spring."""
    theta, theta_dot, psi, psi_dot = state
    st, ct, sp, cp = math.sin(theta), math.cos(theta), math.sin(psi), math.cos(psi)
    total_x = total_y = 0.0
    for kappa, r, k, b in zip(p.spring_angles_rad, p.spring_radii, p.spring_stiffness, p.spring_damping):
        (x, y, z), (_, _, z_dot) = point_and_velocity(theta, theta_dot, psi, psi_dot, r, kappa)
        sk, ck = math.sin(kappa), math.cos(kappa)
        # Eq. 5 and 6 as printed must agree with the rotation-matrix result.
        assert x == pytest.approx(r * (cp * ck + sp * st * sk), abs=1e-15)
        assert y == pytest.approx(r * ct * sk, abs=1e-15)
        assert z == pytest.approx(r * (cp * st * sk - sp * ck), abs=1e-15)
        assert z_dot == pytest.approx(
            r * (-sp * st * sk * psi_dot + cp * ct * sk * theta_dot - cp * ck * psi_dot), abs=1e-13
        )
        m_kx = k * z * y  # Eq. 8 (missing from the text; by symmetry with Eq. 9-11)
        m_ky = -k * z * x  # Eq. 9
        m_bx = b * z_dot * y  # Eq. 10
        m_by = -b * z_dot * x  # Eq. 11
        total_x += m_kx + m_bx
        total_y += m_ky + m_by
    theta_ddot = (torque[0] - total_x - p.bearing_damping_theta * theta_dot) / p.inertia_xx
    psi_ddot = (torque[1] - total_y - p.bearing_damping_psi * psi_dot) / p.inertia_yy
    return np.array([theta_dot, theta_ddot, psi_dot, psi_ddot])


def reference_sensors(state, p: DrumParams) -> np.ndarray:
    """Eq. 13: the spring force ``k z`` behind the sensor points A and B."""
    out = []
    for angle in p.sensor_angles_rad:
        (_, _, z), _ = point_and_velocity(state[0], state[1], state[2], state[3], p.sensor_radius, angle)
        out.append(p.sensor_stiffness * z)
    return np.array(out)


def random_drum(rng: np.random.Generator) -> DrumParams:
    """A random, non-symmetric layout with per-spring k, b and r, and bearing damping."""
    n = int(rng.integers(3, 7))
    return DrumParams(
        spring_angles_rad=tuple(rng.uniform(0.0, 2.0 * math.pi, n)),
        spring_radii=tuple(rng.uniform(0.010, 0.025, n)),
        spring_stiffness=tuple(rng.uniform(500.0, 3000.0, n)),
        spring_damping=tuple(rng.uniform(0.0, 3.0, n)),
        inertia_xx=float(rng.uniform(2e-5, 8e-5)),
        inertia_yy=float(rng.uniform(2e-5, 8e-5)),
        bearing_damping_theta=float(rng.uniform(0.0, 1e-3)),
        bearing_damping_psi=float(rng.uniform(0.0, 1e-3)),
        sensor_angles_rad=tuple(rng.uniform(0.0, 2.0 * math.pi, 2)),
        sensor_radius=float(rng.uniform(0.010, 0.025)),
        sensor_stiffness=float(rng.uniform(500.0, 3000.0)),
        require_observable=False,
    )


DRUMS = [DrumParams.paper()] + [random_drum(np.random.default_rng(seed)) for seed in range(5)]


@pytest.mark.parametrize("drum", DRUMS, ids=["paper"] + [f"random{i}" for i in range(5)])
def test_derivatives_match_per_spring_reference(drum):
    rng = np.random.default_rng(42)
    n = 50
    states = np.column_stack(
        [rng.uniform(-0.6, 0.6, n), rng.uniform(-8, 8, n), rng.uniform(-0.6, 0.6, n), rng.uniform(-8, 8, n)]
    )
    torques = rng.uniform(-0.05, 0.05, (n, 2))
    got = drum_derivatives(states, torques, drum)
    want = np.array([reference_derivatives(x, m, drum) for x, m in zip(states, torques)])
    scale = np.abs(want).max(axis=0)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * scale.max())
    # The batched LumpedDrum path gives the same numbers.
    batch = LumpedDrum.from_params([drum] * n)
    np.testing.assert_array_equal(drum_derivatives(states, torques, batch), got)


@pytest.mark.parametrize("drum", DRUMS, ids=["paper"] + [f"random{i}" for i in range(5)])
def test_sensor_forces_match_eq13(drum):
    rng = np.random.default_rng(7)
    states = rng.uniform(-0.8, 0.8, (40, 4))
    got = sensor_forces(states, drum)
    want = np.array([reference_sensors(x, drum) for x in states])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-13)
    # And the printed closed form of Eq. 13.
    th, ps = states[:, 0], states[:, 2]
    kr = drum.sensor_stiffness * drum.sensor_radius
    printed = np.stack(
        [kr * (np.cos(ps) * np.sin(th) * math.sin(a) - np.sin(ps) * math.cos(a)) for a in drum.sensor_angles_rad],
        axis=1,
    )
    np.testing.assert_allclose(got, printed, rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("drum", DRUMS[:3], ids=["paper", "random0", "random1"])
def test_trajectories_match_reference(drum):
    """Forced large-angle trajectories through solve_ivp: reference vs drum_derivatives."""
    lumped = drum.lumped()

    def torque(t):
        return np.array([0.3 * math.sin(90.0 * t), 0.25 * math.cos(130.0 * t)]) * 0.4

    def rhs_ref(t, x):
        return reference_derivatives(x, torque(t), drum)

    def rhs_core(t, x):
        return drum_derivatives(x[None], torque(t)[None], lumped)[0]

    t = np.linspace(0.0, 0.15, 301)
    x0 = np.array([0.2, -3.0, -0.15, 4.0])
    kw = dict(method="DOP853", t_eval=t, rtol=1e-11, atol=1e-13)
    ref = solve_ivp(rhs_ref, (0, t[-1]), x0, **kw)
    core = solve_ivp(rhs_core, (0, t[-1]), x0, **kw)
    assert ref.success and core.success
    assert np.abs(ref.y[0]).max() > 0.1  # genuinely nonlinear amplitudes
    y_ref = np.array([reference_sensors(x, drum) for x in ref.y.T])
    y_core = sensor_forces(core.y.T, drum)
    err = np.linalg.norm(y_core - y_ref) / np.linalg.norm(y_ref)
    assert err < 1e-8


# -- the compiled kernel against the reference ---------------------------------------------


DEPOSIT_AT = 2.0
DEPOSIT_PHI = 1.1  # rad: moves both axes
DEPOSIT_LENGTH = 0.02  # m
DEPOSIT_PEAK = 0.4  # N
COMMAND = 0.5
LEAD = 0.01  # m of free travel before the band reaches the deposit
N_STEPS = 12


# Both kernels: per robot (v0-v3) and robots innermost (v4, ``physics/lanes.py``).
LAYOUTS = ("per_robot", "robots_innermost")


def _kernel_params(substep_s: float | None = None, layout: str = "per_robot") -> SimulatorParams:
    from leakgym.physics.model_params import TimingParams

    timing = (
        TimingParams(kernel_layout=layout)
        if substep_s is None
        else TimingParams(substep_s=substep_s, kernel_layout=layout)
    )
    return SimulatorParams(noise=NoiseParams.off(), sensor=SensorParams(fsr_effects=False), timing=timing)


def _deposit_row(params: SimulatorParams) -> np.ndarray:
    c = params.contact
    return feature_row(
        FEATURE_DEPOSIT, DEPOSIT_AT, DEPOSIT_PHI, DEPOSIT_LENGTH, DEPOSIT_PEAK, c.band_length, c.approach_length
    )


def run_kernel(direction: int, params: SimulatorParams):
    """One robot at constant speed across one deposit; returns (t, forces, kinematics, s0, v)."""
    row = _deposit_row(params)
    features = np.zeros((1, FEATURE_COLUMNS))
    features[0] = row
    drum = params.drum
    scenario = Scenario(
        features=features,
        joint_positions=np.zeros(0),
        pressure=1e5,
        drum=LumpedDrum.from_params([drum]),
        noise_key=0,
        vibration_phase=0.0,
        section_length=24.0,
    )
    command = direction * COMMAND
    speed = command * params.robot.max_speed
    start = DEPOSIT_AT - direction * (row[contact.COL_REACH] + LEAD)
    sim = BatchSimulator(params, 1)
    sim.load(0, scenario, position=start, speed=speed)
    outs = [sim.step(np.array([command])) for _ in range(N_STEPS)]
    forces = np.concatenate([o.forces[0] for o in outs])
    kinematics = np.concatenate([o.kinematics[0] for o in outs])
    t = np.arange(1, forces.shape[0] + 1) * params.timing.sample_period_s
    return t, forces, kinematics, start, speed


def reference_run(params: SimulatorParams, t: np.ndarray, start: float, speed: float) -> np.ndarray:
    """solve_ivp (rtol 1e-10) of the reference with F_z(t) at s(t) = s0 + v t."""
    drum, c = params.drum, params.contact
    row = _deposit_row(params)
    half = row[contact.COL_REACH]

    def tangential(time):
        offset = start + speed * time - DEPOSIT_AT
        normal = contact.bump_normal_force(offset, DEPOSIT_LENGTH, DEPOSIT_PEAK, c.band_length)
        return (
            contact.friction_sign(speed, c.smoothing_speed)
            * c.friction_coefficient
            * normal
            * (1.0 + c.bump_impact_per_speed * abs(speed))
        )

    def rhs(time, x):
        fz = tangential(time)
        moment = drum.membrane_radius * np.array([-fz * math.sin(DEPOSIT_PHI), fz * math.cos(DEPOSIT_PHI)])
        return reference_derivatives(x, moment, drum)  # Eq. 7 torque into Eq. 12

    # Integrate piecewise: the raised cosine is only C1 at the band's entry and exit.
    t_in, t_out = LEAD / abs(speed), (LEAD + 2.0 * half) / abs(speed)
    knots = [0.0] + [k for k in (t_in, t_out) if k < t[-1]] + [t[-1]]
    x, states = np.zeros(4), []
    for lo, hi in zip(knots[:-1], knots[1:]):
        inside = t[(t > lo) & (t <= hi)] if lo > 0 else t[t <= hi]
        sol = solve_ivp(rhs, (lo, hi), x, method="DOP853", rtol=1e-10, atol=1e-14, dense_output=True)
        assert sol.success
        states.append(sol.sol(inside).T)
        x = sol.y[:, -1]  # the state at hi starts the next piece
    states = np.concatenate(states)
    assert states.shape[0] == t.size
    return np.array([reference_sensors(s, drum) for s in states])


@pytest.fixture(scope="module", params=LAYOUTS)
def kernel_runs(request):
    params = _kernel_params(layout=request.param)
    return params, {d: run_kernel(d, params) for d in (1, -1)}


@pytest.mark.parametrize("direction", [1, -1])
def test_kernel_matches_reference(kernel_runs, direction):
    params, runs = kernel_runs
    t, forces, kinematics, start, speed = runs[direction]
    # Constant speed: v never changes and s = s0 + v t.
    np.testing.assert_array_equal(kinematics[:, 1], speed)
    np.testing.assert_allclose(kinematics[:, 0], start + speed * t, atol=1e-12)
    # The deposit is crossed entirely within the run and produces a real response.
    assert abs(kinematics[-1, 0] - DEPOSIT_AT) > _deposit_row(params)[contact.COL_REACH]
    assert np.abs(forces).max() > 0.05
    want = reference_run(params, t, start, speed)
    err = np.linalg.norm(forces - want) / np.linalg.norm(want)
    assert err < 1e-3, err


@pytest.mark.parametrize("layout", LAYOUTS)
def test_kernel_converges_with_substep(layout):
    """Halving the RK4 substep shrinks the error against the reference by about 16x (with
    two substeps per sample at the smaller one)."""
    errors = []
    for h in (1e-3, 5e-4):
        params = _kernel_params(h, layout)
        t, forces, _, start, speed = run_kernel(1, params)
        want = reference_run(params, t, start, speed)
        errors.append(np.linalg.norm(forces - want) / np.linalg.norm(want))
    assert errors[1] < errors[0] / 8.0, errors


def test_reversing_flips_the_response(kernel_runs):
    _, runs = kernel_runs
    forward, backward = runs[1][1], runs[-1][1]
    # The model is odd in (state, torque) and the bump is even in the offset, so driving
    # the other way through the same deposit gives exactly the negated traces.
    assert np.abs(forward).max() > 0.05
    np.testing.assert_allclose(backward, -forward, rtol=0.0, atol=1e-9 * np.abs(forward).max())
    # Sign from Eq. 7: F_z > 0 (pointing against travel) when moving forward, so the torque
    # impulse is (+R s_phi ..): compare the time integral of y with G(0) times the torque
    # impulse, which the linear model gives exactly for a response that has died out.
    from leakgym.physics.linear import transfer_functions

    params, _ = kernel_runs
    t, _, kinematics, _, speed = runs[1]
    c = params.contact
    fz = (
        contact.friction_sign(speed, c.smoothing_speed)
        * c.friction_coefficient
        * contact.bump_normal_force(kinematics[:, 0] - DEPOSIT_AT, DEPOSIT_LENGTH, DEPOSIT_PEAK, c.band_length)
        * (1.0 + c.bump_impact_per_speed * abs(speed))
    )
    dt = params.timing.sample_period_s
    impulse = params.drum.membrane_radius * fz.sum() * dt * np.array([-math.sin(DEPOSIT_PHI), math.cos(DEPOSIT_PHI)])
    predicted = transfer_functions(params.drum).dc_gain @ impulse
    measured = forward.sum(axis=0) * dt
    np.testing.assert_array_equal(np.sign(measured), np.sign(predicted))
    np.testing.assert_allclose(measured, predicted, rtol=0.1)
    np.testing.assert_allclose(backward.sum(axis=0) * dt, -predicted, rtol=0.1)
