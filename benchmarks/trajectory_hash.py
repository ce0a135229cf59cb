"""Hash of a fixed vector-env trajectory per version: compare two checkouts bit for bit.

A refactor that must keep behaviour bit-identical prints the same hashes before and after::

    python benchmarks/trajectory_hash.py --steps 300
    PYTHONPATH=/path/to/other/checkout python benchmarks/trajectory_hash.py --steps 300

Each hash covers the observations, rewards, terminated/truncated flags and every numeric
info array of 3 sub-envs (seed 7, a short leak-rich section, random speed commands from
seed 0, the default matched-filter detector), then the final drum state. A second hash per
version covers the raw simulator (``BatchSimulator``, no detector) over a larger batch on
feature-dense sections with commands of both signs: every force, kinematics and truth sample.
"""

from __future__ import annotations

import argparse
import hashlib

import numpy as np

import leakgym
from leakgym.envs.config import ENV_VERSIONS
from leakgym.envs.vector import PipeInspectionVectorEnv
from leakgym.digests import LARGE_LEAKS, simulator_hash


def trajectory_hash(version: str, steps: int) -> tuple[str, float, int]:
    """``(sha256, summed episode return, alarms)`` of the fixed trajectory of ``version``."""
    env = PipeInspectionVectorEnv(
        3,
        version=version,
        scenario={"section_length": 4.0, "joint_spacing": 2.0, "leak_count_range": [1, 2]},
        episode={"max_time_s": 5.0},
    )
    digest = hashlib.sha256()
    obs, _ = env.reset(seed=7)
    digest.update(obs.tobytes())
    rng = np.random.default_rng(0)
    for _ in range(steps):
        out = env.step(rng.uniform(-0.3, 1.0, (3, 1)).astype(np.float32))
        for x in out[:4]:
            digest.update(np.asarray(x).tobytes())
        for key in sorted(out[4]):
            value = out[4][key]
            if isinstance(value, np.ndarray) and value.dtype != object:
                digest.update(key.encode())
                digest.update(value.tobytes())
    digest.update(env.core.sim.drum_state.tobytes())
    return digest.hexdigest(), float(env.core.episode_return.sum()), int(env.core.alarm_count.sum())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    args = parser.parse_args()
    print(f"leakgym from {leakgym.__file__}")
    for version in ENV_VERSIONS:
        digest, total, alarms = trajectory_hash(version, args.steps)
        print(f"{version} {digest} return={total:.6f} alarms={alarms}")
    for version in ENV_VERSIONS:
        print(f"{version} simulator {simulator_hash(version, args.steps)}")
    # Large holes at high pressure drive the drum onto its stop and lift springs (v1's envelope).
    print(f"v1 simulator, large leaks {simulator_hash('v1', args.steps, **LARGE_LEAKS)}")
    print(f"v4 simulator, large leaks {simulator_hash('v4', args.steps, **LARGE_LEAKS)}")  # the flagged full path


if __name__ == "__main__":
    main()
