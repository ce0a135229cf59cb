"""Leak detectors that run inside the environments: the protocol and the model-based baseline."""

from .matched_filter import MatchedFilterDetector
from .protocol import DetectorOutput, LeakDetector, check_detector
from .scan import TraceScan, scan_trace

__all__ = ["DetectorOutput", "LeakDetector", "check_detector", "MatchedFilterDetector", "TraceScan", "scan_trace"]
