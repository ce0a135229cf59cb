"""Kernel cost per part of the model: drum substeps/s of v0/v1 variants, one thread, best of 3.

    [PYTHONPATH=CHECKOUT] [T=threads] [N=batch] python ablate_kernel.py [substrings of variant names]

Prints which leakgym it imported, so two checkouts can be run back to back (A/B).
"""

import os
import sys
import time
from pathlib import Path

import numba
import numpy as np

import leakgym

print(leakgym.__file__)
sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # benchmarks/
from bench_simulator import BARE, loaded_simulator
from leakgym.envs.config import build_config

numba.set_num_threads(int(os.environ.get("T", "1")))
N = int(os.environ.get("N", "1024"))
V = {
    "v0 full": dict(version="v0"),
    "v0 no features": dict(version="v0", scenario={"joints": False, "deposits": False, "leak_count_range": [0, 0]}),
    "v0 no noise": dict(
        version="v0", noise={"sensor_white": False, "roughness": False, "vibration": False, "drift": False}
    ),
    "v0 dense": dict(
        version="v0", scenario={"section_length": 100.0, "joint_spacing": 0.25, "leak_count_range": [100, 100]}
    ),
    "v1 full": dict(version="v1"),
    "bare": None,
}
names = [n for n in V if not sys.argv[1:] or any(a in n for a in sys.argv[1:])]
sims = {}
for n in names:
    try:
        p = BARE if V[n] is None else build_config(**V[n]).simulator
    except Exception as e:
        print(n, "skipped", e)
        continue
    sims[n] = loaded_simulator(p, N, 40)
best = dict.fromkeys(sims, 0.0)
c = np.full(N, 0.5)
for r in range(3):
    for n, sim in sims.items():
        sim.step(c)
        t = time.perf_counter()
        k = 0
        while time.perf_counter() - t < 0.4:
            sim.step(c)
            k += 1
        best[n] = max(best[n], k * N * 40 / (time.perf_counter() - t))
print("load", os.getloadavg())
for n in best:
    print(f"{n:20s} {best[n] / 1e6:6.2f} M  {1e9 / best[n]:6.1f} ns")
