"""Model-based estimation of the leak torque: input reconstruction and the Cramér-Rao bound.

- :class:`InputReconstructor` (``input_reconstruction``): Kalman smoothing of the augmented
  drum model to reconstruct the leak torque, its angle, peak force and passing time; it also
  meets the :class:`~leakgym.detectors.LeakDetector` protocol.
- ``crb``: numerical Fisher information and Cramér-Rao bounds for the leak angle and force
  from the simulator itself, the closed-form sinusoid bound it is checked against, and
  efficiency functions.
"""

from .crb import (
    LeakBound,
    SinusoidBound,
    SNRBins,
    bound_std,
    efficiency,
    efficiency_by_snr,
    leak_fisher,
    numerical_fisher,
    phi_fz_crb,
    sinusoid_crb,
)
from .input_reconstruction import Calibration, InputReconstructor, ReconstructionConfig, ReconstructionOutput
from .passes import PassWindows, simulate_passes

__all__ = [
    "Calibration",
    "InputReconstructor",
    "LeakBound",
    "PassWindows",
    "ReconstructionConfig",
    "ReconstructionOutput",
    "SNRBins",
    "SinusoidBound",
    "bound_std",
    "efficiency",
    "efficiency_by_snr",
    "leak_fisher",
    "numerical_fisher",
    "phi_fz_crb",
    "simulate_passes",
    "sinusoid_crb",
]
