"""The kernel's packed tables: named columns and packing agree, field by field."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from leakgym.physics import drum_params as dp
from leakgym.physics import model_params as mp
from leakgym.physics.drum_params import LUMPED_FIELDS, DrumParams, LumpedDrum
from leakgym.physics.packing import column_indices, pack


def test_drum_table_columns_round_trip():
    lumped = LumpedDrum.randomized(DrumParams.paper(), 3, np.random.default_rng(0), 0.1)
    table = lumped.packed()
    assert table.shape == (3, dp.D_SIZE)
    columns = [getattr(dp, f"D_{name.upper()}") for name in LUMPED_FIELDS]
    assert columns == list(range(dp.D_SIZE))
    rebuilt = LumpedDrum(**{name: table[:, getattr(dp, f"D_{name.upper()}")] for name in LUMPED_FIELDS})
    for name in LUMPED_FIELDS:
        np.testing.assert_array_equal(getattr(rebuilt, name), getattr(lumped, name), err_msg=name)
    assert table[0, dp.D_LEVER_ARM] == DrumParams.paper().membrane_radius


def test_model_vector_columns_are_the_named_parameters():
    contact = mp.ContactParams(band_length=0.0123, compression_only_springs=True, seal_loss=False)
    noise = mp.NoiseParams(vibration_hz_per_speed=31.5)
    sensor = mp.SensorParams(fsr_exponent=1.25)
    robot = mp.RobotParams(max_speed=1.1)
    timing = mp.TimingParams()
    drum = DrumParams.paper()
    vector = mp.pack_model(contact, noise, sensor, robot, timing, drum=drum)
    assert vector.shape == (mp.M_SIZE,)
    columns = [getattr(mp, f"M_{name.upper()}") for name in mp.MODEL_FIELDS]
    assert columns == sorted(columns) and columns[0] == 0
    assert mp.M_SIZE == mp.M_SPRINGS + 4 * mp.MAX_ENVELOPE_SPRINGS
    assert vector[mp.M_MAX_SPEED] == 1.1 and vector[mp.M_BAND] == 0.0123
    assert vector[mp.M_VIB_HZ] == 31.5 and vector[mp.M_FSR_EXP] == 1.25
    assert vector[mp.M_SEAL_SPEED] == math.inf  # seal loss off
    assert vector[mp.M_N_SPRINGS] == drum.n_springs
    springs = vector[mp.M_SPRINGS :].reshape(mp.MAX_ENVELOPE_SPRINGS, 4)
    np.testing.assert_allclose(springs[: drum.n_springs, 2], drum.spring_radii)
    assert not springs[drum.n_springs :].any()
    off = mp.pack_model(dataclasses.replace(contact, compression_only_springs=False), noise, sensor, robot, timing)
    assert off[mp.M_SLACK] == 0.0 and not off[mp.M_SPRINGS :].any()


@pytest.mark.parametrize(
    ("module", "prefix", "fields", "widths"),
    [(dp, "D", dp.LUMPED_FIELDS, None), (mp, "M", mp.MODEL_FIELDS, mp.MODEL_WIDTHS)],
    ids=["drum", "model"],
)
def test_written_out_column_constants_are_exactly_the_numbered_fields(module, prefix, fields, widths):
    expected = column_indices(prefix, fields, widths)
    written = {name: value for name, value in vars(module).items() if name.startswith(f"{prefix}_") and name.isupper()}
    assert written == expected
    assert all(type(value) is int for value in written.values())


def test_pack_refuses_missing_or_unknown_fields():
    names = ("a", "b", "wide")
    widths = {"wide": 3}
    assert column_indices("X", names, widths) == {"X_A": 0, "X_B": 1, "X_WIDE": 2, "X_SIZE": 5}
    np.testing.assert_array_equal(pack(names, dict(a=1, b=2, wide=[3, 4, 5]), widths), [1, 2, 3, 4, 5])
    with pytest.raises(KeyError, match="missing: \\['b'\\]"):
        pack(names, dict(a=1, wide=0.0), widths)
    with pytest.raises(KeyError, match="unknown: \\['c'\\]"):
        pack(names, dict(a=1, b=2, wide=0.0, c=3), widths)


def test_contact_force_arguments_are_shared_and_honour_the_switches():
    from leakgym.detectors.response import leak_pulse
    from leakgym.estimation.passes import leak_force_shape
    from leakgym.simulator import SimulatorParams

    contact = mp.ContactParams()
    vector = mp.pack_model(contact, mp.NoiseParams(), mp.SensorParams(), mp.RobotParams(), mp.TimingParams())
    columns = (mp.M_BAND, mp.M_APPROACH_GAIN, mp.M_APPROACH_LENGTH, mp.M_SEAL_SPEED, mp.M_SEAL_DIAMETER)
    assert tuple(vector[list(columns)]) == contact.leak_force_args()
    off = mp.ContactParams(seal_loss=False, approach_suction=False).leak_force_args()
    assert off[1] == 0.0 and off[3] == math.inf
    # Seal loss lowers the peak force at speed (the estimation copy follows the switch) ...
    params = SimulatorParams()
    sealed = leak_force_shape(params, 1.0e-3, 0.8)[0]
    unsealed = leak_force_shape(dataclasses.replace(params, contact=mp.ContactParams(seal_loss=False)), 1.0e-3, 0.8)[0]
    assert sealed < 0.9 * unsealed
    # ... while the peak-normalised template pulse does not depend on it: at constant speed the
    # seal efficiency is a constant factor, which the normalisation divides out.
    time = np.linspace(-0.02, 0.02, 401)
    np.testing.assert_allclose(
        leak_pulse(time, 0.8, mp.ContactParams(seal_loss=False), 1.0e-3),
        leak_pulse(time, 0.8, contact, 1.0e-3),
        rtol=1e-13,
        atol=1e-15,
    )
