"""Learned leak detection: the LeakNet classifier/regressor, its training, checkpoints, the
``TorchDetector`` the environments run, and the evaluation against the baselines and the bound."""

from .checkpoint import CheckpointError
from .detector import TorchDetector

__all__ = ["CheckpointError", "TorchDetector"]
