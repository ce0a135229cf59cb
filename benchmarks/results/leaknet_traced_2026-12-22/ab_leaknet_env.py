"""Env-steps/s of v1 (and v4) with the shipped LeakNet, this checkout; prints one line per N."""

import os, sys, time, numpy as np, torch

torch.set_num_threads(1)
import leakgym
from leakgym.envs import PipeInspectionVectorEnv

version = sys.argv[1]
out = []
for n in (1, 16, 32, 64):
    env = PipeInspectionVectorEnv(n, version=version, detector="pretrained")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [rng.uniform(0.2, 1.0, size=(n, 1)).astype(np.float32) for _ in range(60)]
    for a in acts[:5]:
        env.step(a)
    best = 1e9
    for _ in range(3):
        t = time.perf_counter()
        for a in acts:
            env.step(a)
        best = min(best, (time.perf_counter() - t) / len(acts))
    out.append(f"N={n}: {n / best:,.0f}")
print(leakgym.__file__.split('/')[2], version, "; ".join(out), "load %.2f" % os.getloadavg()[0])
