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
from gymnasium import spaces
from gymnasium.utils import seeding

import leakgym
from leakgym.envs.build import env_detector
from leakgym.envs.config import build_config
from leakgym.envs.core import InspectionCore
from leakgym.figures import new_figure, save_png
from leakgym.io.atomic import atomic_open
from leakgym.io.errors import CheckpointError
from leakgym.io.jsonfiles import atomic_write_json
from leakgym.io.locks import locks_output
from leakgym.validation import ConfigError, require_int

from .baselines import ConstantSpeedPolicy, HeuristicPolicy, OracleParams, OraclePolicy, baseline_policies
from .checkpoint import ObservationNormalizer, load_model, read_meta
from .residual import ResidualPolicy, augmented_space
from .rollout import EpisodeResults, EpisodeTrace, run_episodes
from .targets import CONFIDENCE, SPEEDUP, dominance, oracle_gap, reward_consistency, versus

METRICS = ("return", "recall", "effective_speed_m_s", "false_alarms_per_km", "phi_mae_deg", "seconds_per_leak")
METRIC_LABELS = {
    "return": "return",
    "recall": "recall",
    "false_alarms_per_km": "FA/km",
    "phi_mae_deg": "phi MAE deg",
    "effective_speed_m_s": "eff. speed m/s",
    "seconds_per_leak": "s per leak",
}
BOOTSTRAP = 2000


class SB3Policy:
    """A trained SB3 model behind the baselines' ``predict`` interface (normalised obs,
    deterministic actions)."""

    def __init__(self, model, normalizer: ObservationNormalizer, name: str) -> None:
        self.model = model
        self.normalizer = normalizer
        self.name = name

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        action, _ = self.model.predict(self.normalizer(np.asarray(observation)), deterministic=True)
        return action, None


def resolve_policy_path(policy: str | os.PathLike, best: bool = False) -> Path:
    """A run directory's final model (or ``best_model.zip`` with ``best``), a zip itself, or
    ``"pretrained"``: the default policy shipped in the package."""
    from leakgym.envs import ENV_IDS

    from .training import env_name

    if os.fspath(policy) == "pretrained":
        from leakgym.shipped import pretrained_path

        try:
            return pretrained_path("policy")
        except FileNotFoundError as exc:
            raise CheckpointError(str(exc)) from None
    path = Path(policy)
    if path.is_dir():
        names = ["best_model.zip"] if best else [f"{env_name(i)}.zip" for i in ENV_IDS]
        for name in names:
            if (path / name).is_file():
                return path / name
        raise CheckpointError(f"run directory {os.fspath(path)!r} has no {' or '.join(names)}")
    if not path.is_file():
        raise CheckpointError(f"policy {os.fspath(path)!r} is neither a run directory nor a model zip")
    return path


# -- metrics -----------------------------------------------------------------------------
def _ratio(num: np.ndarray, den: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """sum(num[idx]) / sum(den[idx]) for each resample row of ``idx`` (NaN where 0 / 0)."""
    n, d = num[idx].sum(axis=-1), den[idx].sum(axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(d > 0, n / np.where(d > 0, d, 1.0), np.nan)


def metric_samples(results: EpisodeResults, idx: np.ndarray) -> dict[str, np.ndarray]:
    """Every metric for each row of episode indices ``idx`` (shape (..., E))."""
    errors = np.nan_to_num(results.phi_errors, nan=0.0).sum(axis=1)
    counts = np.isfinite(results.phi_errors).sum(axis=1)
    km = results.distance / 1000.0
    return {
        "return": results.episode_return[idx].mean(axis=-1),
        "recall": _ratio(results.leaks_found, results.leaks_total, idx),
        "false_alarms_per_km": _ratio(results.false_alarms, km, idx),
        "phi_mae_deg": np.degrees(_ratio(errors, counts, idx)),
        "effective_speed_m_s": _ratio(results.distance, results.mission_time, idx),
        "seconds_per_leak": _ratio(results.mission_time, results.leaks_found, idx),
    }


def _finite_or_none(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def summarize(results: EpisodeResults, resamples: np.ndarray) -> dict[str, Any]:
    """Point estimates with percentile bootstrap intervals, plus episode counts."""
    everything = np.arange(results.seeds.size)
    point = metric_samples(results, everything)
    boot = metric_samples(results, resamples)
    alpha = (1.0 - CONFIDENCE) / 2.0
    out: dict[str, Any] = {}
    for key in METRICS:
        samples = boot[key][np.isfinite(boot[key])]
        low, high = np.quantile(samples, [alpha, 1.0 - alpha]) if samples.size else (np.nan, np.nan)
        out[key] = {"mean": _finite_or_none(point[key]), "low": _finite_or_none(low), "high": _finite_or_none(high)}
    out["counts"] = {
        "episodes": int(results.seeds.size),
        "leaks_total": int(results.leaks_total.sum()),
        "leaks_found": int(results.leaks_found.sum()),
        "false_alarms": int(results.false_alarms.sum()),
        "completed_sections": int(results.terminated.sum()),
        "reversals": int(results.reversals.sum()),
        "rechecks": int(results.rechecks.sum()),
        "pipe_m": float(results.distance.sum()),
        "mission_time_s": float(results.mission_time.sum()),
    }
    return out


# -- output ------------------------------------------------------------------------------
def format_table(summary: dict[str, dict[str, Any]]) -> str:
    """A fixed-width table: one row per policy, value [ci_low, ci_high] per metric."""

    def cell(m: dict[str, Any], digits: int) -> str:
        if m["mean"] is None:
            return "n/a"
        low = "n/a" if m["low"] is None else f"{m['low']:.{digits}f}"
        high = "n/a" if m["high"] is None else f"{m['high']:.{digits}f}"
        return f"{m['mean']:.{digits}f} [{low}, {high}]"

    digits = {
        "return": 2,
        "recall": 3,
        "false_alarms_per_km": 1,
        "phi_mae_deg": 1,
        "effective_speed_m_s": 3,
        "seconds_per_leak": 1,
    }
    rows = [["policy", *[METRIC_LABELS[k] for k in METRICS]]]
    for name, stats in summary.items():
        rows.append([name, *[cell(stats[k], digits[k]) for k in METRICS]])
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def pareto_figure(summary: dict[str, dict[str, Any]], constants: Sequence[str], path: Path) -> None:
    """Recall against effective speed with 95 % intervals: the constant-speed front, the
    heuristic and the trained policy."""
    fig = new_figure(6.4, 4.6, dpi=110)
    ax = fig.add_subplot(1, 1, 1)

    def point(name):
        s, r = summary[name]["effective_speed_m_s"], summary[name]["recall"]
        return (
            s["mean"],
            r["mean"],
            [[s["mean"] - s["low"]], [s["high"] - s["mean"]]],
            [[r["mean"] - r["low"]], [r["high"] - r["mean"]]],
        )

    xs = [summary[n]["effective_speed_m_s"]["mean"] for n in constants]
    ys = [summary[n]["recall"]["mean"] for n in constants]
    order = np.argsort(xs)
    ax.plot(np.asarray(xs)[order], np.asarray(ys)[order], "-", color="0.6", zorder=1, label="constant-speed front")
    for name in summary:
        x, y, xerr, yerr = point(name)
        if name in constants:
            style = dict(fmt="o", color="0.35", markersize=5)
            ax.annotate(
                name.replace("constant ", ""),
                (x, y),
                textcoords="offset points",
                xytext=(4, 4),
                fontsize=7,
                color="0.35",
            )
        elif name == "heuristic":
            style = dict(fmt="s", color="tab:orange", markersize=7, label="heuristic")
        elif name == "oracle":
            style = dict(fmt="D", color="tab:green", markersize=6, label="oracle (knows the leaks)")
        else:
            style = dict(fmt="*", color="tab:blue", markersize=12, label=name)
        ax.errorbar(x, y, xerr=xerr, yerr=yerr, capsize=2, zorder=3, **style)
    ax.set_xlabel("effective inspection speed (m of pipe per s of mission time)")
    ax.set_ylabel("recall (leaks found / leaks present)")
    ax.set_title("Recall against effective speed (95 % bootstrap intervals)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    save_png(fig, path)


def reversal_steps(speed: np.ndarray, dead_band: float = 0.02) -> np.ndarray:
    """Steps where the direction of travel changes, with a dead band (m/s) so that jitter
    around standstill is not counted."""
    direction = 0
    out = []
    for k, v in enumerate(speed):
        new = 1 if v > dead_band else (-1 if v < -dead_band else direction)
        if direction and new != direction:
            out.append(k)
        direction = new
    return np.asarray(out, dtype=np.int64)


def episode_figure(trace: EpisodeTrace, name: str, seed: int, path: Path) -> None:
    """Position, speed, force and detector traces of one episode, with the leaks, joints,
    alarms (found / false) and reversals marked."""
    a = trace.arrays()
    t = a["time"]
    fig = new_figure(8.0, 11.0, dpi=110)
    grid = fig.add_gridspec(5, 1, height_ratios=(2.0, 2.0, 1.2, 1.5, 1.0))
    map_ax = fig.add_subplot(grid[0])
    pos_ax = fig.add_subplot(grid[1])
    speed_ax, force_ax, score_ax = (fig.add_subplot(grid[i], sharex=pos_ax) for i in (2, 3, 4))
    axes = [map_ax, pos_ax, speed_ax, force_ax, score_ax]
    # Speed against position: what the policy does where (joints, leaks, alarms, reversals).
    map_ax.plot(a["position"], a["speed"], color="tab:blue", linewidth=1.0, label="speed")
    for j in trace.joints:
        map_ax.axvline(j, color="0.6", linestyle=":", linewidth=1)
    for x, found in zip(trace.leak_position, trace.leak_found):
        map_ax.axvline(x, color="tab:green" if found else "tab:red", linewidth=1.4, alpha=0.8)
    if a["alarm_time"].size:
        at_speed = np.interp(a["alarm_time"], t, a["speed"])
        m = a["alarm_matched"]
        map_ax.plot(a["alarm_position"][m], at_speed[m], "^", color="tab:green", markersize=8, label="alarm at a leak")
        map_ax.plot(a["alarm_position"][~m], at_speed[~m], "x", color="tab:red", markersize=8, label="false alarm")
    turns = reversal_steps(a["speed"])
    if turns.size:
        map_ax.plot(a["position"][turns], a["speed"][turns], "o", mfc="none", color="k", markersize=7, label="reversal")
    map_ax.axhline(0.0, color="0.5", linewidth=0.8)
    map_ax.plot([], [], color="tab:green", label="leak (found)")
    map_ax.plot([], [], color="tab:red", label="leak (missed)")
    map_ax.plot([], [], color="0.6", linestyle=":", label="joint")
    map_ax.set_xlabel("position along the section (m)")
    map_ax.set_ylabel("speed (m/s)")
    map_ax.set_xlim(0.0, trace.section_length)
    map_ax.legend(loc="lower right", fontsize=7, ncol=3)
    map_ax.set_title(f"{name}: episode seed {seed}, speed against position", fontsize=10)
    pos_ax.plot(t, a["position"], color="tab:blue", label="position")
    for j in trace.joints:
        pos_ax.axhline(j, color="0.6", linestyle=":", linewidth=1)
    for x, found in zip(trace.leak_position, trace.leak_found):
        pos_ax.axhline(x, color="tab:green" if found else "tab:red", linewidth=1.2, alpha=0.8)
    matched = a["alarm_matched"]
    if matched.size:
        pos_ax.plot(
            a["alarm_time"][matched],
            a["alarm_position"][matched],
            "^",
            color="tab:green",
            markersize=8,
            label="alarm (leak found or re-check)",
        )
        pos_ax.plot(
            a["alarm_time"][~matched],
            a["alarm_position"][~matched],
            "x",
            color="tab:red",
            markersize=8,
            label="false alarm",
        )
    flips = reversal_steps(a["speed"])
    if flips.size:
        pos_ax.plot(t[flips], a["position"][flips], "o", mfc="none", color="k", markersize=7, label="reversal")
        for ax in (speed_ax, force_ax):
            for k in flips:
                ax.axvline(t[k], color="k", linewidth=0.6, alpha=0.4)
    pos_ax.plot([], [], color="tab:green", label="leak (found)")
    pos_ax.plot([], [], color="tab:red", label="leak (missed)")
    pos_ax.plot([], [], color="0.6", linestyle=":", label="joint")
    pos_ax.set_ylabel("position (m)")
    pos_ax.legend(loc="upper left", fontsize=7, ncol=2)
    pos_ax.set_title("position, speed, forces and detector score against time", fontsize=10)
    speed_ax.plot(t, a["speed"], color="tab:blue", label="speed")
    speed_ax.axhline(0.0, color="0.5", linewidth=0.8)
    speed_ax.set_ylabel("speed (m/s)")
    ts = np.arange(a["forces"].shape[0]) * trace.sample_period_s + trace.sample_period_s
    force_ax.plot(ts, a["forces"][:, 0], color="k", linewidth=0.6, label="y1 (A)")
    force_ax.plot(ts, a["forces"][:, 1], color="tab:red", linewidth=0.6, alpha=0.8, label="y2 (B)")
    force_ax.set_ylabel("sensor force (N)")
    force_ax.legend(loc="upper right", fontsize=7)
    score_ax.plot(t, a["score"], color="tab:purple")
    score_ax.axhline(1.0, color="tab:red", linestyle="--", linewidth=0.8)
    score_ax.set_ylabel("score / threshold")
    score_ax.set_xlabel("mission time (s)")
    fig.align_ylabels(axes)
    fig.tight_layout()
    save_png(fig, path)


def save_gif(frames: list[np.ndarray], path: Path, fps: float) -> None:
    """An animated GIF of rgb_array frames (Pillow, which matplotlib depends on)."""
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    with atomic_open(path, "wb") as handle:
        images[0].save(
            handle, format="GIF", save_all=True, append_images=images[1:], duration=int(round(1000.0 / fps)), loop=0
        )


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
    det = env_detector(spec, config)
    low, high = InspectionCore(1, config, det).observation_bounds()
    space = spaces.Box(low, high, dtype=np.float32)
    residual = bool(meta.get("residual", False))
    if residual:
        space = augmented_space(space)
    model, meta = load_model(path, space)
    name = str(meta.get("algo", "policy")).upper()  # report key stays "PPO"; "residual" says which kind
    normalizer = ObservationNormalizer(meta.get("normalization"))
    trained = (
        ResidualPolicy(model, normalizer, HeuristicPolicy(config), name)
        if residual
        else SB3Policy(model, normalizer, name)
    )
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
        "policy": os.fspath(path),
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


def _fmt_ratio(value) -> str:
    return "n/a" if value is None else f"{value:.2f}"


def dominance_lines(report: dict[str, Any]) -> list[str]:
    """Human-readable verdicts of the targets: the constant-speed front, the heuristic, the oracle gap."""
    lines = []
    for name, d in report["dominance"].items():
        lines.append(
            f"{name}: recall {d['recall']:.3f} [{d['recall_ci'][0]:.3f}, {d['recall_ci'][1]:.3f}] at "
            f"{d['effective_speed']:.3f} m/s; fastest constant speed with recall >= it: {d['front_reference']} "
            f"(recall {d['front_reference_recall']:.3f} at {d['front_reference_effective_speed']:.3f} m/s), speed "
            f"ratio {d['speed_ratio_vs_front_reference']:.2f} (target >= {SPEEDUP}) -> dominates the front: "
            f"{'YES' if d['dominates'] else 'no'}; speed ratio against the front interpolated at its recall "
            f"{_fmt_ratio(d.get('speed_ratio_vs_interpolated_front'))}, against the best-return constant speed "
            f"({d['best_constant']}) {d['speed_ratio_vs_best_constant']:.2f}"
        )
    v = report.get("versus_heuristic")
    if v:
        rd = v["return_difference"]
        lines.append(
            f"return minus the heuristic's: {rd['mean']:+.2f} [{rd['low']:+.2f}, {rd['high']:+.2f}]; "
            f"(speed, recall) dominated by the heuristic's: {'yes' if v['point_dominated'] else 'no'} "
            f"-> target met: {'YES' if v['met'] else 'no'}"
        )
    gap = report.get("oracle_gap_closed")
    if gap:
        parts = [
            f"{n} {g['mean']:.2f}" for n, g in gap.items() if g["mean"] is not None and not n.startswith("constant")
        ]
        lines.append("fraction of the heuristic-to-oracle return gap closed: " + ", ".join(parts))
    rc = report.get("reward_consistency")
    if rc:
        bad = ", ".join(f"{v['better']} > {v['worse']}" for v in rc["violations"]) or "none"
        lines.append(
            f"reward consistency: {rc['dominating_pairs']} pairs where one policy is better on recall, "
            f"speed and false alarms; return disagrees on: {bad}"
        )
    return lines


__all__ = ["METRICS", "SB3Policy", "dominance", "evaluate_policies", "format_table", "resolve_policy_path"]
