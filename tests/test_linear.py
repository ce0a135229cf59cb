"""Linear model (Eq. 14-23), transfer functions (Eq. 28), sensitivity (Eq. 25-27) and the
parameter validation that guards them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from leakgym.physics.drum import drum_derivatives, sensor_forces
from leakgym.physics.drum_params import DrumParams
from leakgym.physics.linear import (
    is_controllable,
    is_input_observable,
    is_observable,
    linear_model,
    optimality_rule_check,
    second_order_form,
    sensor_sensitivity,
    transfer_functions,
)
from leakgym.config.checks import ConfigError


def generic_drum() -> DrumParams:
    """A non-symmetric layout (coupled axes) with per-spring k, b, r and bearing damping."""
    return DrumParams(
        spring_angles_rad=(0.3, 1.9, 3.3, 4.0, 5.6),
        spring_radii=(0.015, 0.018, 0.020, 0.016, 0.019),
        spring_stiffness=(1200.0, 1800.0, 900.0, 1500.0, 2100.0),
        spring_damping=(0.8, 1.5, 0.3, 2.2, 1.1),
        inertia_xx=3.1e-5,
        inertia_yy=4.7e-5,
        bearing_damping_theta=2e-4,
        bearing_damping_psi=5e-4,
        sensor_angles_rad=(0.5, 2.4),
        sensor_radius=0.016,
        sensor_stiffness=1700.0,
    )


def test_symmetric_layout_matrices_match_eq21_23():
    p = DrumParams.paper()
    a, b, c = linear_model(p)
    kappa = np.asarray(p.spring_angles_rad)
    k, bb, r = p.spring_stiffness[0], p.spring_damping[0], p.spring_radii[0]
    s, co = np.sin(kappa), np.cos(kappa)
    ixx, iyy = p.inertia_xx, p.inertia_yy
    # Eq. 21 term by term (plus the psi bearing term, beyond the paper).
    assert a[1, 0] == pytest.approx(-np.sum(k * r**2 * s**2) / ixx, rel=1e-12)
    assert a[1, 1] == pytest.approx(-np.sum(bb * r**2 * s**2) / ixx, rel=1e-12)
    assert a[3, 2] == pytest.approx(-np.sum(k * r**2 * co**2) / iyy, rel=1e-12)
    assert a[3, 3] == pytest.approx(-(np.sum(bb * r**2 * co**2) + p.bearing_damping_psi) / iyy, rel=1e-12)
    # Eq. 24 decouples the axes: A23, A24, A41, A42 vanish.
    for i, j in ((1, 2), (1, 3), (3, 0), (3, 1)):
        assert abs(a[i, j]) < 1e-12 * abs(a[1, 0]), (i, j)
    np.testing.assert_array_equal(a[0], [0, 1, 0, 0])
    np.testing.assert_array_equal(a[2], [0, 0, 0, 1])
    np.testing.assert_allclose(b, [[0, 0], [1 / ixx, 0], [0, 0], [0, 1 / iyy]], rtol=1e-15)  # Eq. 22
    kr = p.sensor_stiffness * p.sensor_radius
    al, be = p.sensor_angles_rad
    np.testing.assert_allclose(
        c, kr * np.array([[math.sin(al), 0, -math.cos(al), 0], [math.sin(be), 0, -math.cos(be), 0]]), rtol=1e-14
    )  # Eq. 23
    # The calibration gives back Table I through the linear model.
    wn = np.sqrt(-np.array([a[1, 0], a[3, 2]]))
    np.testing.assert_allclose(wn, [159.42, 146.63], rtol=1e-12)
    np.testing.assert_allclose(-np.array([a[1, 1], a[3, 3]]) / (2 * wn), [0.077, 0.118], rtol=1e-12)


@pytest.mark.parametrize("drum", [DrumParams.paper(), generic_drum()], ids=["paper", "generic"])
def test_linear_model_is_the_jacobian_at_rest(drum):
    a, b, c = linear_model(drum)
    eps = 1e-6
    zero_state, zero_torque = np.zeros((1, 4)), np.zeros((1, 2))
    jac_x = np.zeros((4, 4))
    jac_c = np.zeros((2, 4))
    for j in range(4):
        dx = np.zeros((1, 4))
        dx[0, j] = eps
        jac_x[:, j] = (drum_derivatives(dx, zero_torque, drum) - drum_derivatives(-dx, zero_torque, drum))[0] / (
            2 * eps
        )
        jac_c[:, j] = (sensor_forces(dx, drum) - sensor_forces(-dx, drum))[0] / (2 * eps)
    jac_u = np.zeros((4, 2))
    for j in range(2):
        du = np.zeros((1, 2))
        du[0, j] = eps
        jac_u[:, j] = (drum_derivatives(zero_state, du, drum) - drum_derivatives(zero_state, -du, drum))[0] / (2 * eps)
    np.testing.assert_allclose(jac_x, a, rtol=1e-7, atol=1e-7 * np.abs(a).max())
    np.testing.assert_allclose(jac_u, b, rtol=1e-7, atol=1e-7 * np.abs(b).max())
    np.testing.assert_allclose(jac_c, c, rtol=1e-7, atol=1e-7 * np.abs(c).max())
    if abs(drum.k_sc) > 1e-3 * drum.k_ss:  # the generic layout: the coupling is really exercised
        assert abs(a[1, 2]) > 0.1 * abs(a[1, 0]) and abs(a[3, 0]) > 0.1 * abs(a[3, 2])


@pytest.mark.parametrize("drum", [DrumParams.paper(), generic_drum()], ids=["paper", "generic"])
def test_transfer_functions_match_resolvent(drum):
    a, b, c = linear_model(drum)
    g = transfer_functions(drum)
    points = np.array([0.0, 30j, 150j, 160j, -20 + 90j, 400 - 50j])
    got = g(points)
    assert got.shape == (points.size, 2, 2)
    for s, value in zip(points, got):
        want = c @ np.linalg.solve(s * np.eye(4) - a, b)
        np.testing.assert_allclose(value, want, rtol=1e-8, atol=1e-10 * np.abs(want).max())
    np.testing.assert_allclose(g.dc_gain, -c @ np.linalg.solve(a, b), rtol=1e-9)


def test_second_order_form_is_eq28():
    p = DrumParams.paper()
    axes = second_order_form(p)
    g = transfer_functions(p)
    s = np.array([5j, 100j, 147j, 159j, -30 + 200j])
    np.testing.assert_allclose(axes(s), g(s), rtol=1e-9)
    assert axes.wn == pytest.approx((159.42, 146.63), rel=1e-12)
    assert axes.zeta == pytest.approx((0.077, 0.118), rel=1e-12)
    # Eq. 28's sign pattern for alpha = pi/4, beta = 3 pi/4: [[K1, -K2], [K1, K2]].
    k1, k2 = axes.gain[0, 0], axes.gain[1, 1]
    assert k1 > 0 and k2 > 0
    np.testing.assert_allclose(axes.gain, [[k1, -k2], [k1, k2]], rtol=1e-12)
    # K = R k r sin(alpha) / K_ss, in N of sensor force per N of F_z.
    assert k1 == pytest.approx(
        p.membrane_radius * p.sensor_stiffness * p.sensor_radius * math.sin(math.pi / 4) / p.k_ss, rel=1e-12
    )
    with pytest.raises(ValueError, match="couples"):
        second_order_form(generic_drum())


@pytest.mark.parametrize("drum", [DrumParams.paper(), generic_drum()], ids=["paper", "generic"])
def test_sensitivity_eq27_matches_finite_difference(drum):
    phi = np.linspace(0.0, 2 * math.pi, 13)
    got = sensor_sensitivity(drum, phi)
    assert got.shape == (13, 2)
    eps = 1e-7
    for i, angle in enumerate(phi):
        # Eq. 26: a rotation delta chi about e_phi is (delta theta, delta psi) = (-s_phi, c_phi) delta chi.
        direction = np.array([[-math.sin(angle), 0.0, math.cos(angle), 0.0]])
        fd = (sensor_forces(eps * direction, drum) - sensor_forces(-eps * direction, drum))[0] / (2 * eps)
        np.testing.assert_allclose(got[i], fd, rtol=1e-6, atol=1e-6)
    kr = drum.sensor_stiffness * drum.sensor_radius
    closed = -kr * np.cos(np.asarray(drum.sensor_angles_rad)[None, :] - phi[:, None])  # Eq. 27
    np.testing.assert_allclose(got, closed, rtol=1e-12, atol=1e-12 * kr)


def test_optimality_rule():
    p = DrumParams.paper()
    check = optimality_rule_check(p)
    assert check.holds
    assert check.peak_sensitivity == pytest.approx(p.sensor_stiffness * p.sensor_radius, rel=1e-6)
    # Orthogonal sensors: ||dy/dchi|| = k r at every leak angle.
    lo, hi = check.design_norm_range
    assert hi - lo < 1e-9 * hi
    skew = optimality_rule_check(p.replace(sensor_angles_rad=(math.pi / 4, math.pi / 4 + math.pi / 3)))
    assert skew.holds
    assert skew.design_norm_range[1] - skew.design_norm_range[0] > 0.3 * skew.design_norm_range[1]


def test_design_is_controllable_observable_input_observable():
    a, b, c = linear_model(DrumParams.paper())
    assert is_controllable(a, b)
    assert is_observable(a, c)
    assert is_input_observable(a, b, c)
    # One sensor: observable (distinct modes), but the 2-D torque cannot be recovered.
    assert is_observable(a, c[:1])
    assert not is_input_observable(a, b, c[:1])


@pytest.mark.parametrize(
    "field, value, pattern",
    [
        ("inertia_xx", -1e-5, "inertia_xx must be > 0"),
        ("inertia_yy", 0.0, "inertia_yy must be > 0"),
        ("inertia_xx", float("nan"), "inertia_xx must be finite"),
        ("spring_stiffness", (1490.0, 0.0, 1490.0, 1490.0), r"spring_stiffness\[1\] must be > 0"),
        ("spring_stiffness", (1490.0, 1490.0, -5.0, 1490.0), r"spring_stiffness\[2\] must be > 0"),
        ("spring_radii", (0.0175, 0.0175, 0.0175, -0.01), r"spring_radii\[3\] must be > 0"),
        ("spring_radii", (float("nan"),) * 4, r"spring_radii\[0\] must be finite"),
        ("spring_damping", (-1.0, 0.0, 0.0, 0.0), r"spring_damping\[0\] must be >= 0"),
        ("sensor_radius", 0.0, "sensor_radius must be > 0"),
        ("sensor_stiffness", float("inf"), "sensor_stiffness must be finite"),
        ("membrane_radius", float("nan"), "membrane_radius must be finite"),
        ("bearing_damping_psi", -1e-4, "bearing_damping_psi must be >= 0"),
        ("spring_stiffness", (1490.0, 1490.0), "spring_stiffness must have 4 entries"),
    ],
)
def test_drum_params_validation_names_the_field(field, value, pattern):
    with pytest.raises(ConfigError, match=pattern):
        DrumParams.paper(**{field: value})


@pytest.mark.parametrize("beta", [math.pi / 4, 5 * math.pi / 4, -3 * math.pi / 4])
def test_unobservable_sensor_angles_are_refused(beta):
    with pytest.raises(ConfigError, match="sensor_angles_rad"):
        DrumParams.paper(sensor_angles_rad=(math.pi / 4, beta))
    p = DrumParams.paper(sensor_angles_rad=(math.pi / 4, beta), require_observable=False)
    a, b, c = linear_model(p)
    assert not is_input_observable(a, b, c)
    assert is_observable(a, c)  # distinct modes: still state-observable (see the rule analysis)


@pytest.mark.parametrize("alpha", [0.0, math.pi / 2])
def test_single_sensor_on_an_axis_is_not_observable(alpha):
    """A sensor at alpha = 0 sees psi only, at alpha = pi/2 theta only; the two axes are
    decoupled (K_sc = B_sc = 0), so the other axis is unobservable. The raw Kalman matrix
    has singular values down to ~1e-14 against ~1e7: rounding residue (k r cos(pi/2) =
    1.6e-15), which a per-column normalisation would blow up into a full rank."""
    from leakgym.physics.linear import observability_matrix

    p = DrumParams.paper(sensor_angles_rad=(alpha, alpha + 1.0))
    a, b, c = linear_model(p)
    sigma = np.linalg.svd(observability_matrix(a, c[:1]), compute_uv=False)
    assert sigma[2] / sigma[0] < 1e-15  # rank 2 in exact arithmetic
    assert not is_observable(a, c[:1])
    assert is_observable(a, c)  # the pair (alpha, alpha + 1) sees both axes
    # The same layout but with coupled axes (an extra spring off the symmetric pattern):
    # one sensor on an axis sees both modes again.
    coupled = generic_drum().replace(sensor_angles_rad=(alpha, alpha + 1.0))
    a, b, c = linear_model(coupled)
    assert is_observable(a, c[:1])


def test_controllability_rank_uses_singular_values():
    a, b, c = linear_model(DrumParams.paper())
    assert is_controllable(a, b)
    assert not is_controllable(a, b[:, :1])  # a torque about x alone cannot move psi (decoupled)
    assert is_controllable(a, b[:, :1] + b[:, 1:])  # a diagonal torque reaches both modes
