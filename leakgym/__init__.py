"""leakgym: simulation, Gymnasium environments and learning for in-pipe robotic leak detection.

``import leakgym`` registers the ids of ``leakgym.envs.ENV_TABLE`` with Gymnasium: use
``leakgym/PipeInspection-v4`` (the paper's task: ``leakgym/PaperInspection-v0``);
``gym.make("leakgym:leakgym/PipeInspection-v4")`` works without the import.
"""

from .version import __version__

from .physics.drum_params import DrumParams, LumpedDrum
from .simulator import BatchSimulator, SimulatorParams
from .envs.registry import register_envs as _register_envs

_register_envs()

__all__ = ["BatchSimulator", "DrumParams", "LumpedDrum", "SimulatorParams", "__version__"]
