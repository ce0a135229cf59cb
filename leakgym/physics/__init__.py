"""Pure batched physics of the drum: parameters, nonlinear model, linear model, integrator."""

from .drum import drum_acceleration, drum_derivatives, leak_torque, sensor_forces, sensor_pair
from .drum_params import DrumParams, LumpedDrum
from .linear import is_controllable, is_observable, linear_model

__all__ = [
    "DrumParams", "LumpedDrum", "drum_acceleration", "drum_derivatives", "leak_torque",
    "sensor_forces", "sensor_pair", "linear_model", "is_controllable", "is_observable",
]
