"""Evaluate a trained speed policy against every baseline on the same held-out sections.

Each policy (the trained one, the constant-speed grid, the heuristic) plays one episode per
seed ``seed, seed + 1, ..., seed + episodes - 1``, batched in one inspection core
(:mod:`.rollout`), with the environment configuration and detector stored in the policy
checkpoint (or another detector). Figures per policy, each with a 95 % bootstrap interval
over episodes (the same resamples for every policy):

* ``return``: mean undiscounted episode return;
* ``recall``: leaks found / leaks present, :math:`\\sum_e f_e / \\sum_e n_e`;
* ``false_alarms_per_km``: false alarms per km of pipe inspected;
* ``phi_mae_deg``: mean absolute angle error of the found leaks, degrees;
* ``effective_speed_m_s``: pipe inspected per second of mission time,
  :math:`\\sum_e d_e / \\sum_e T_e` (m/s), with :math:`d_e` the farthest position reached;
* ``seconds_per_leak``: mission time per leak found, :math:`\\sum_e T_e / \\sum_e f_e`.

Each is reported as ``{"mean", "low", "high"}`` (the point estimate over all episodes and
the interval); these names are the report's interface. The privileged oracle
(:class:`~.baselines.OraclePolicy`) bounds what speed control can reach with the detector
in the loop; ``oracle_gap_closed`` places each policy between the heuristic (0) and the
oracle (1) by return, :math:`(R - R_h) / (R_o - R_h)`, with its interval.

Pareto dominance over the constant-speed front is judged two ways: against the
constant speed with the best return (recall no lower, effective speed at least 1.2 times
higher), and against the front interpolated linearly at the policy's own effective speed
(recall higher with non-overlapping intervals).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium.utils import seeding

import leakgym
from leakgym.benchmark.metrics import EpisodeResults
from leakgym.config.checks import ConfigError, require_int
from leakgym.envs.build import env_detector
from leakgym.envs.config import build_config
from leakgym.envs.registry import ENV_IDS
from leakgym.io.errors import CheckpointError
from leakgym.io.jsonfiles import atomic_write_json
from leakgym.io.locks import locks_output
from leakgym.provenance import provenance

from .baselines import ConstantSpeedPolicy, OracleParams, OraclePolicy, baseline_policies
from .checkpoint import read_meta
from .episode_figure import episode_figure
from .gif import save_gif
from .metrics import BOOTSTRAP, CONFIDENCE, summarize
from .pareto import pareto_figure
from .rollout import run_episodes
from .targets import dominance, oracle_gap, reward_consistency, versus
from .trained_policy import model_hashes, resolve_policy_path, trained_policy


def example_seed(config, seeds: np.ndarray) -> int:
    """Index of the first section with a leak (for the example-episode figure)."""
    for i, s in enumerate(seeds):
        if config.simulator.sample_scenario(seeding.np_random(int(s))[0]).leaks.shape[0] > 0:
            return i
    return 0


# -- entry point -------------------------------------------------------------------------
@locks_output("out_dir", command="evaluate")
def evaluate_policies(
    policy_path: str | os.PathLike,
    episodes: int,
    seed: int,
    out_dir: str | os.PathLike,
    detector: Any = None,
    *,
    render: bool = False,
    best: bool = False,
    progress: bool = True,
    commands: Sequence[float] | None = None,
    render_every: int = 10,
    oracle: OracleParams | None = None,
) -> dict[str, Any]:
    """Run the policy and every baseline on seeds ``seed .. seed + episodes - 1``; write the
    JSON report and the figures to ``out_dir`` and return the report.

    Parameters
    ----------
    policy_path : path
        A run directory (its final model, or ``best_model.zip`` with ``best``) or a model zip.
    episodes, seed : int
    out_dir : path
    detector : optional
        Detector spec replacing the checkpoint's (``"matched_filter"`` or a ``.pt`` path).
    render : bool
        Also save the example episode as an animated GIF of rgb_array frames.
    commands : sequence of float, optional
        Normalised speeds of the constant-speed grid.
    render_every : int
        Control steps between rendered frames.

    Returns
    -------
    dict
        The report written to ``out_dir/evaluation.json``.
    """
    episodes = require_int("episodes", episodes, minimum=1)
    render_every = require_int("render_every", render_every, minimum=1)
    seed = require_int("seed", seed, minimum=0)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = resolve_policy_path(policy_path, best)
    meta = read_meta(path)
    try:
        config = build_config(meta["env_config"])
    except (ConfigError, KeyError, TypeError) as exc:
        raise CheckpointError(
            f"policy checkpoint {os.fspath(path)!r} holds an environment config this leakgym cannot build: {exc}"
        ) from None
    spec = meta.get("detector", "matched_filter") if detector is None else detector
    hashes = model_hashes(path, meta, spec)
    det = env_detector(spec, config)
    trained, meta = trained_policy(path, config, det)
    name, residual = trained.name, bool(meta.get("residual", False))
    policies = [trained, *baseline_policies(config, commands), OraclePolicy(config, oracle)]
    constants = [p.name for p in policies if isinstance(p, ConstantSpeedPolicy)]
    seeds = np.arange(seed, seed + episodes)
    trace_row = example_seed(config, seeds)
    results: dict[str, EpisodeResults] = {}
    trace = None
    for policy in policies:
        is_main = policy is policies[0]
        results[policy.name], policy_trace = run_episodes(
            config,
            det,
            policy,
            seeds,
            trace_row=trace_row if is_main else None,
            render_every=render_every if (render and is_main) else 0,
            progress=progress,
            desc=policy.name,
        )
        if is_main:
            trace = policy_trace
    resamples = np.random.default_rng(seed).integers(0, episodes, size=(BOOTSTRAP, episodes))
    summary = {n: summarize(r, resamples) for n, r in results.items()}
    figures = {"pareto": "pareto.png", "example_episode": "example_episode.png"}
    pareto_figure(summary, constants, out / figures["pareto"])
    episode_figure(trace, name, int(seeds[trace_row]), out / figures["example_episode"])
    if render:
        figures["render"] = "example_episode.gif"
        save_gif(trace.frames, out / figures["render"], fps=1.0 / (render_every * config.timing.control_period_s))
    report = {
        "leakgym_version": leakgym.__version__,
        "provenance": provenance(meta.get("env_id"), config) if meta.get("env_id") in ENV_IDS else None,
        "policy": os.fspath(path),
        **hashes,
        "algo": meta.get("algo"),
        "residual": residual,
        "policy_timesteps": meta.get("num_timesteps"),
        "detector": spec if isinstance(spec, str) else repr(spec),
        "episodes": episodes,
        "seeds": [int(seeds[0]), int(seeds[-1])],
        "confidence": CONFIDENCE,
        "bootstrap_resamples": BOOTSTRAP,
        "policies": summary,
        "dominance": {n: dominance(results, constants, n, resamples) for n in (name, "heuristic")},
        "versus_heuristic": versus(results, name, "heuristic", resamples),
        "oracle_gap_closed": oracle_gap(results, resamples),
        "reward_consistency": reward_consistency(summary),
        "example_episode_seed": int(seeds[trace_row]),
        "figures": figures,
    }
    atomic_write_json(out / "evaluation.json", report)
    return report
