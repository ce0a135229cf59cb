"""Bit-for-bit fingerprints of the simulator's outputs, to check that a change keeps them identical."""

from __future__ import annotations

import hashlib

import numpy as np

from .envs.config import build_config
from .simulator import BatchSimulator

# Large holes at high pressure drive the drum onto its stop and lift springs (v1's envelope).
LARGE_LEAKS = {"leak_diameter_mm_range": [4.0, 10.0], "pressure_bar_range": [5.0, 6.0], "leak_count_range": [4, 6]}


def simulator_hash(version: str, steps: int, n: int = 300, seed: int = 1, **scenario) -> str:
    """sha256 of every output sample of ``n`` robots (the threaded kernel) over ``steps``
    control steps: dense joints and leaks, speed commands in [-1, 1] with some stops, all
    drawn from ``seed`` (``tests/test_kernel_pinned.py`` pins short runs of it,
    ``benchmarks/trajectory_hash.py`` prints long ones)."""
    params = build_config(
        version=version, scenario={"section_length": 4.0, "joint_spacing": 0.25, "leak_count_range": [2, 4], **scenario}
    ).simulator
    sim = BatchSimulator(params, n)
    rng = np.random.default_rng(seed)
    for i in range(n):
        sim.load(i, params.sample_scenario(rng), position=rng.uniform(0.0, 3.0), speed=rng.uniform(-0.5, 1.0))
    digest = hashlib.sha256()
    for _ in range(steps):
        commands = np.where(rng.random(n) < 0.1, 0.0, rng.uniform(-1.0, 1.0, n))
        out = sim.step(commands, active=rng.random(n) < 0.95)
        for x in (out.forces, out.kinematics, out.truth):
            digest.update(x.tobytes())
    for x in (sim.drum_state, sim.robot_state, sim.counters):
        digest.update(x.tobytes())
    return digest.hexdigest()
