import sys, numpy as np, json
from leakgym.envs import build_config
from leakgym.learned.detector import TorchDetector
from leakgym_agents.speed.baselines import HeuristicPolicy
from leakgym_agents.speed.rollout import run_episodes
from leakgym.envs.build import env_detector

out = {}
for v in sys.argv[1].split(","):
    config = build_config(version=v)
    import torch

    torch.set_num_threads(1)
    from leakgym.detectors.factory import make_detector

    det = make_detector("leakgym/pretrained/leaknet.pt", config.simulator)
    res, _ = run_episodes(config, det, HeuristicPolicy(config), np.arange(1000, 1000 + int(sys.argv[2])))
    fa = np.asarray(res.false_alarms)
    out[v] = fa.tolist()
    print(
        v,
        "total",
        fa.sum(),
        "sections with FA",
        np.count_nonzero(fa),
        "max per section",
        fa.max(),
        "hist",
        np.bincount(fa.astype(int)).tolist(),
        "first 300:",
        fa[:300].sum(),
    )
