"""leakgym: simulation, Gymnasium environments and learning for in-pipe robotic leak detection.

``import leakgym`` registers ``leakgym/PipeInspection-v0`` with Gymnasium;
``gym.make("leakgym:leakgym/PipeInspection-v0")`` works without the import.
"""

__version__ = "0.1.0"

from .physics import DrumParams, LumpedDrum  # noqa: E402
from .simulator import BatchSimulator, SimulatorParams  # noqa: E402
from .envs import register_envs as _register_envs  # noqa: E402

_register_envs()

__all__ = ["BatchSimulator", "DrumParams", "LumpedDrum", "SimulatorParams", "__version__"]
