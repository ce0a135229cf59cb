"""The v0/v1/bare kernel on one thread for a fixed time (a target for perf record).

python kern_loop.py v0|v1|bare SECONDS
"""

import sys, time, numpy as np, numba

sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2]))  # benchmarks/
from bench_simulator import BARE, loaded_simulator
from leakgym.envs.config import build_config

numba.set_num_threads(1)
version = sys.argv[1]
secs = float(sys.argv[2])
params = BARE if version == "bare" else build_config(version=version).simulator
sim = loaded_simulator(params, 1024, 40)
c = np.full(1024, 0.5)
sim.step(c)
t = time.perf_counter()
k = 0
while time.perf_counter() - t < secs:
    sim.step(c)
    k += 1
print(version, k * 1024 * 40 / (time.perf_counter() - t) / 1e6, "M substeps/s")
