"""Pure batched physics of the drum: parameters, nonlinear model, linear model, integrator."""

from .cache_guard import drop_stale_kernels

drop_stale_kernels()  # before any cached kernel loads: numba does not see changes across files

from .drum import drum_acceleration, drum_derivatives, leak_torque, sensor_forces, sensor_pair
from .drum_params import DrumParams, LumpedDrum
from .linear import is_controllable, is_observable, linear_model

__all__ = [
    "DrumParams",
    "LumpedDrum",
    "drum_acceleration",
    "drum_derivatives",
    "leak_torque",
    "sensor_forces",
    "sensor_pair",
    "linear_model",
    "is_controllable",
    "is_observable",
]
