"""Shared fixtures: small, fast environment configurations and cheap test detectors."""

from __future__ import annotations

import os

# As train.py does: one BLAS thread, so BLAS does not fight numba's threads for 2 cores.
for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from leakgym.detectors.protocol import DetectorOutput  # noqa: E402


class EnergyDetector:
    """A deliberately simple detector for testing the env machinery independently of the
    baseline: score = detrended window energy over a fixed noise level; phi from the mean
    force direction. It meets the LeakDetector protocol and is deterministic."""

    window_samples = 64
    threshold = 6.0

    def score_windows(self, forces, speed, pressure):
        centred = forces - forces.mean(axis=1, keepdims=True)
        score = (centred**2).mean(axis=(1, 2)) / 0.02**2
        peak = np.abs(centred).sum(axis=2).argmax(axis=1)
        mean = forces.mean(axis=1)
        phi = np.arctan2(mean[:, 1] - mean[:, 0], mean[:, 0] + mean[:, 1]) % (2 * np.pi)
        return DetectorOutput(score, phi, np.sqrt(score) * 0.02, peak.astype(np.int64))


class QuietDetector:
    """A protocol-conforming detector that never responds (score 0 everywhere), for tests of
    the observation layout and the training plumbing that need no detection."""

    window_samples = 32
    threshold = 1.0

    def score_windows(self, forces, speed, pressure):
        n = forces.shape[0]
        return DetectorOutput(np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n, dtype=np.int64))


# A short section with a leak-rich scenario, so episodes end within a few hundred steps.
SMALL = dict(
    scenario={
        "section_length": 4.0,
        "joint_spacing": 2.0,
        "start_margin": 0.5,
        "min_feature_gap": 0.3,
        "leak_count_range": [1, 2],
        "deposit_count_range": [0, 1],
    },
    episode={"max_time_s": 6.0},
)


@pytest.fixture
def energy_detector():
    return EnergyDetector()


@pytest.fixture
def quiet_detector():
    return QuietDetector()


@pytest.fixture
def small_kwargs():
    return {**SMALL, "detector": EnergyDetector()}
