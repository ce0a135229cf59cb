"""The learned detector's inference side: LeakNet, its checkpoints and ``TorchDetector``.

Importing this package imports torch; ``leakgym`` itself does not, so environments with the
model-based detectors never load it. Training lives in ``leakgym_agents.detection``.
"""

from .checkpoint import load_model, read_checkpoint, save_checkpoint
from .detector import TorchDetector
from .model import LeakNet, ModelParams, run_model

__all__ = [
    "LeakNet",
    "ModelParams",
    "TorchDetector",
    "load_model",
    "read_checkpoint",
    "run_model",
    "save_checkpoint",
]
