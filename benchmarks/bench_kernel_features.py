"""What each v1 effect costs in the compiled kernel: drum substeps/s with one effect off at a time.

Run ``python benchmarks/bench_kernel_features.py`` (``--threads 1`` by default, so the
figures are per core and less disturbed by other jobs). Every row is the v1 full model
(``build_config(version="v1").simulator``) with one setting changed, measured in the same
process, interleaved over ``--rounds`` rounds; the table gives the best round of each.
To compare two checkouts, run it once per checkout back to back (``PYTHONPATH=...``).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from bench_simulator import BARE, loaded_simulator  # this folder is on sys.path when run as a script
from leakgym.envs.config import build_config
from leakgym.simulator import BatchSimulator, SimulatorParams

# The noise model's switches (``NoiseParams``), all off in the rows that say "no noise".
NOISE_SWITCHES = ("roughness", "vibration", "stick_slip", "drift", "sensor_white")
# Each variant: the v1 model with these section overrides (None: another reference model).
VARIANTS = {
    "v1 full model": {},
    "  friction tanh (no Dahl)": {"contact": {"friction_model": "tanh"}},
    "  seal speed law (no dwell)": {"contact": {"seal_model": "speed"}},
    "  no end stop": {"contact": {"end_stop": False}},
    "  no compression-only springs": {"contact": {"compression_only_springs": False}},
    "  no membrane detach": {"contact": {"membrane_detach": False}},
    "  no envelope (3 above)": {
        "contact": {"end_stop": False, "compression_only_springs": False, "membrane_detach": False}
    },
    "  roughness temporal": {"noise": {"roughness_model": "temporal"}},
    "  no roughness": {"noise": {"roughness": False}},
    "  no vibration": {"noise": {"vibration": False}},
    "  no stick-slip": {"noise": {"stick_slip": False}},
    "  no drift": {"noise": {"drift": False}},
    "  no sensor white noise": {"noise": {"sensor_white": False}},
    "  no noise (the five above)": {"noise": dict.fromkeys(NOISE_SWITCHES, False)},
    "  no FSR hysteresis": {"sensor": {"hysteresis": False}},
    "  no FSR nonlinearity": {"sensor": {"nonlinear": False}},
    "  no FSR effects": {"sensor": {"fsr_effects": False}},
    "  no noise, no FSR effects": {"noise": dict.fromkeys(NOISE_SWITCHES, False), "sensor": {"fsr_effects": False}},
    "  no features (no leaks, joints)": {"scenario": {"joints": False, "deposits": False, "leak_count_range": [0, 0]}},
    # Long enough that the robots stay among the features for the whole measurement.
    "v1 dense features (joints every 0.25 m, a leak per metre)": {
        "scenario": {"section_length": 100.0, "joint_spacing": 0.25, "leak_count_range": [100, 100]}
    },
    "v0 full model": None,
    "bare drum": None,
}


VERSION = "v1"  # --version: the model the variants change (v1's physics: v1, v2 or v3)


def variant_params(name: str) -> SimulatorParams:
    if name == "v0 full model":
        return build_config(version="v0").simulator
    if name == "bare drum":
        return BARE
    return build_config(version=VERSION, **VARIANTS[name]).simulator


def rate(sim: BatchSimulator, seconds: float) -> float:
    """Drum substeps/s of ``sim.step`` at command 0.5, over at least ``seconds``."""
    commands = np.full(sim.n, 0.5)
    sim.step(commands)
    calls, start = 0, time.perf_counter()
    while True:
        sim.step(commands)
        calls += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            break
    return calls * sim.n * sim.samples_per_step * sim.params.timing.substeps_per_sample / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1024, help="batch size")
    parser.add_argument("--samples", type=int, default=40, help="sensor samples per call")
    parser.add_argument("--seconds", type=float, default=0.4, help="time per measurement")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--version",
        choices=("v1", "v2", "v3", "v4"),
        default="v1",
        help="the model the variants change (v3: the ziggurat normals)",
    )
    parser.add_argument("--variants", nargs="+", default=None, help="substrings of the variant names to run")
    parser.add_argument(
        "--quick", action="store_true", help="a smoke run: 64 robots, 0.05 s per measurement, one round"
    )
    args = parser.parse_args()
    if args.quick:
        args.n, args.seconds, args.rounds = 64, 0.05, 1
    global VERSION
    VERSION = args.version
    import numba

    numba.set_num_threads(args.threads)
    names = [v for v in VARIANTS if args.variants is None or any(s in v for s in args.variants)]
    sims = {name: loaded_simulator(variant_params(name), args.n, args.samples) for name in names}
    best = dict.fromkeys(names, 0.0)
    for _ in range(args.rounds):
        for name in names:
            best[name] = max(best[name], rate(sims[name], args.seconds))
    load = os.getloadavg()
    print(
        f"# kernel cost per v1 effect over {VERSION}: N={args.n}, {args.threads} thread(s), best of {args.rounds}; "
        f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}"
    )
    print("| model | M drum substeps/s | ns per substep |")
    print("|---|---:|---:|")
    for name in names:
        print(f"| {name} | {best[name] / 1e6:.2f} | {1e9 / best[name]:.1f} |")


if __name__ == "__main__":
    main()
