"""Leak detectors that run inside the environments: the protocol and the model-based baseline."""

from .protocol import DetectorOutput, LeakDetector, check_detector

__all__ = ["DetectorOutput", "LeakDetector", "check_detector"]
