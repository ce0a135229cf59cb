"""Eq. 7 is written once: ``drum.leak_torque``, which the kernel's wall torque calls."""

from __future__ import annotations

import numpy as np

from leakgym.physics import contact, feature_scan
from leakgym.physics import model_params as mp
from leakgym.physics.drum import leak_torque, leak_torque_trig
from leakgym.scenario import feature_row


def test_leak_torque_is_eq7_and_its_trig_form_agrees():
    phi = np.linspace(0.0, 2.0 * np.pi, 13)
    mx, my = leak_torque(0.3, phi, 0.05)
    np.testing.assert_allclose(mx, -0.3 * 0.05 * np.sin(phi), rtol=1e-15, atol=1e-18)
    np.testing.assert_allclose(my, 0.3 * 0.05 * np.cos(phi), rtol=1e-15, atol=1e-18)
    tx, ty = leak_torque_trig(0.3, np.sin(phi), np.cos(phi), 0.05)
    np.testing.assert_array_equal(tx, mx)
    np.testing.assert_array_equal(ty, my)


def test_kernel_wall_torque_is_the_sum_of_eq7_over_the_features():
    c = mp.ContactParams()
    model = mp.pack_model(c, mp.NoiseParams(), mp.SensorParams(), mp.RobotParams(), mp.TimingParams())
    leak = feature_row(contact.FEATURE_LEAK, 1.0, 2.1, 4e-3, 3e5, c.band_length, c.approach_length)
    joint = feature_row(contact.FEATURE_JOINT, 1.002, -0.7, 0.01, 2.0, c.band_length, c.approach_length)
    features = np.stack([leak, joint])
    leak_fz, other_fz, arm_x, arm_y = feature_scan.feature_forces(features, 0, 2, 1.001, 0.4, 1.0, 0.5, 0.0, model)
    assert leak_fz != 0.0 and other_fz != 0.0  # both features act
    lever = 0.05
    expected = np.add(leak_torque(leak_fz, 2.1, lever), leak_torque(other_fz, -0.7, lever))
    np.testing.assert_allclose((lever * arm_x, lever * arm_y), expected, rtol=1e-13)
