"""Pure batched physics of the drum: parameters, nonlinear model, linear model, integrator."""

from .cache_guard import drop_stale_kernels

drop_stale_kernels()  # before any cached kernel loads: numba does not see changes across files

from .drum import drum_acceleration, drum_derivatives, leak_torque, sensor_forces, sensor_pair  # noqa: E402 (after the cache guard)
from .drum_params import DrumParams, LumpedDrum  # noqa: E402 (after the cache guard)
from .linear import is_controllable, is_observable, linear_model  # noqa: E402 (after the cache guard)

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
