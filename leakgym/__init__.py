"""leakgym: simulation, Gymnasium environments and learning for in-pipe robotic leak detection."""

__version__ = "0.1.0"

from .physics import DrumParams, LumpedDrum  # noqa: E402

__all__ = ["DrumParams", "LumpedDrum", "__version__"]
