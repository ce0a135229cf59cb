"""How often a native vector env and a SyncVectorEnv of single envs differ, per version.

Both run the same seeds and random commands with one shared detector (the default matched
filter unless ``--detector`` names another), and every step's observations, rewards and
flags are compared bit for bit. A step counts as differing if any sub-env differs; after
the first difference the trajectories part, so the first differing step is printed too.

    python benchmarks/batch_invariance.py --versions v0 v1 v2 --envs 64 --steps 600
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from gymnasium.vector import SyncVectorEnv

from leakgym.envs.config import ENV_VERSIONS
from leakgym.envs.pipe_inspection import PipeInspectionEnv
from leakgym.envs.vector import PipeInspectionVectorEnv
from leakgym.envs.build import env_detector
from leakgym.envs.config import build_config


def differing_steps(version: str, n: int, steps: int, detector_spec) -> tuple[int, int | None]:
    """``(differing steps, first differing step or None)`` of ``version`` with ``n`` envs."""
    detector = env_detector(detector_spec, build_config(version=version))
    native = PipeInspectionVectorEnv(n, version=version, detector=detector)
    reference = SyncVectorEnv([lambda: PipeInspectionEnv(version=version, detector=detector) for _ in range(n)])
    native.reset(seed=100)
    reference.reset(seed=100)
    rng = np.random.default_rng(1)
    commands = np.clip(rng.normal(0.55, 0.6, size=(steps, n, 1)), -1.0, 1.0).astype(np.float32)
    count, first = 0, None
    for t, a in enumerate(commands):
        out_n, out_r = native.step(a), reference.step(a)
        if not all(np.array_equal(x, y) for x, y in zip(out_n[:4], out_r[:4])):
            count += 1
            first = t if first is None else first
    return count, first


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--versions", nargs="+", default=list(ENV_VERSIONS), choices=ENV_VERSIONS)
    parser.add_argument("--envs", type=int, default=64, help="sub-envs (default 64)")
    parser.add_argument("--steps", type=int, default=600, help="random steps (default 600)")
    parser.add_argument(
        "--detector", default=None, help="detector spec (default: the matched filter; 'pretrained' for LeakNet)"
    )
    parser.add_argument("--quick", action="store_true", help="a smoke run: 4 sub-envs, 30 steps")
    args = parser.parse_args()
    if args.quick:
        args.envs, args.steps = 4, 30
    print("| version | detector | sub-envs | steps | differing steps | first |")
    print("|---|---|---:|---:|---:|---:|")
    for version in args.versions:
        start = time.perf_counter()
        count, first = differing_steps(version, args.envs, args.steps, args.detector)
        print(
            f"| {version} | {args.detector or 'matched_filter'} | {args.envs} | {args.steps} | {count} | "
            f"{'-' if first is None else first} |  ({time.perf_counter() - start:.0f} s)",
            flush=True,
        )


if __name__ == "__main__":
    main()
