"""Aggregates of a sweep's trials across seeds: mean, median and interquartile mean with
stratified bootstrap confidence intervals, as a table and a per-config seed-spread figure."""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

METRICS = ("return", "recall", "effective_speed_m_s", "false_alarms_per_km")
CONFIDENCE = 0.95
BOOTSTRAP = 2000


def iqm(values: np.ndarray, axis: int = -1) -> np.ndarray:
    """Interquartile mean: the mean of the middle 50 % (``scipy.stats.trim_mean(x, 0.25)``)."""
    from scipy.stats import trim_mean

    return trim_mean(values, 0.25, axis=axis)


STATISTICS = {"mean": lambda x: np.mean(x, axis=-1), "median": lambda x: np.median(x, axis=-1), "iqm": iqm}


def bootstrap_interval(
    scores: np.ndarray, statistic, rng: np.random.Generator, resamples: int = BOOTSTRAP
) -> tuple[float, float]:
    """Percentile CI of ``statistic`` over runs resampled with replacement. With one task the
    stratified bootstrap of Agarwal et al. (2021) resamples the runs of that task, as here."""
    n = scores.size
    draws = scores[rng.integers(0, n, size=(resamples, n))]
    values = statistic(draws)
    alpha = (1.0 - CONFIDENCE) / 2.0
    low, high = np.quantile(values, [alpha, 1.0 - alpha])
    return float(low), float(high)


def _point(entry: Mapping[str, Any] | None) -> float:
    if not entry:
        return math.nan
    value = entry.get("mean", entry.get("value"))
    return math.nan if value is None else float(value)


def _metric(policy: Mapping[str, Any], name: str) -> float:
    aliases = {"effective_speed_m_s": ("effective_speed_m_s", "effective_speed")}
    for key in aliases.get(name, (name,)):
        if key in policy:
            return _point(policy[key])
    return math.nan


def aggregate(results: Sequence[Mapping[str, Any]], seed: int = 0) -> dict[str, Any]:
    """Per config: the trained policy's per-seed scores and, for each metric, mean, median and
    IQM with bootstrap CIs. Configs are ordered by IQM return, best first."""
    rng = np.random.default_rng(seed)
    configs: dict[str, list[Mapping[str, Any]]] = {}
    for result in results:
        configs.setdefault(result["config"], []).append(result)
    out: dict[str, Any] = {"confidence": CONFIDENCE, "bootstrap_resamples": BOOTSTRAP, "configs": {}}
    for key, runs in configs.items():
        runs = sorted(runs, key=lambda r: r["seed"])
        entry: dict[str, Any] = {
            "seeds": [r["seed"] for r in runs],
            "overrides": runs[0]["overrides"],
            "train_s": [r["train_s"] for r in runs],
            "metrics": {},
        }
        for metric in METRICS:
            scores = np.array([_metric(r["policies"][r["policy"]], metric) for r in runs])
            block: dict[str, Any] = {"per_seed": [None if not np.isfinite(v) else float(v) for v in scores]}
            finite = scores[np.isfinite(scores)]
            for stat, fn in STATISTICS.items():
                if finite.size == 0:
                    block[stat] = {"value": None, "low": None, "high": None}
                    continue
                low, high = bootstrap_interval(finite, fn, rng)
                block[stat] = {"value": float(fn(finite[None, :])[0]), "low": low, "high": high}
            entry["metrics"][metric] = block
        heuristic = [_metric(r["policies"].get("heuristic", {}), "return") for r in runs]
        entry["heuristic_return"] = float(np.nanmean(heuristic)) if np.isfinite(heuristic).any() else None
        out["configs"][key] = entry
    order = sorted(out["configs"], key=lambda k: -(out["configs"][k]["metrics"]["return"]["iqm"]["value"] or -math.inf))
    out["configs"] = {k: out["configs"][k] for k in order}
    return out


def format_markdown(summary: Mapping[str, Any]) -> str:
    """A table: per config, seeds, then IQM [CI], mean and median of the return, and IQM recall/speed."""
    lines = [
        "| config | seeds | return IQM [95% CI] | return mean | return median | recall IQM | speed IQM m/s |"
        " heuristic return |",
        "|---|---:|---|---:|---:|---:|---:|---:|",
    ]

    def fmt(block, key="value", digits=2):
        value = block[key]
        return "n/a" if value is None else f"{value:.{digits}f}"

    for key, entry in summary["configs"].items():
        ret = entry["metrics"]["return"]
        heur = entry["heuristic_return"]
        lines.append(
            f"| {key} | {len(entry['seeds'])} | {fmt(ret['iqm'])} [{fmt(ret['iqm'], 'low')}, {fmt(ret['iqm'], 'high')}]"
            f" | {fmt(ret['mean'])} | {fmt(ret['median'])} | {fmt(entry['metrics']['recall']['iqm'], digits=3)}"
            f" | {fmt(entry['metrics']['effective_speed_m_s']['iqm'], digits=3)}"
            f" | {'n/a' if heur is None else f'{heur:.2f}'} |"
        )
    return "\n".join(lines) + "\n"


def seeds_figure(summary: Mapping[str, Any], results: Sequence[Mapping[str, Any]], path) -> None:
    """Each config's per-seed returns (dots) with the IQM and its CI (bar), and the heuristic."""
    from leakgym.figures import new_figure, save_png

    keys = list(summary["configs"])
    fig = new_figure(7.0, 1.6 + 0.5 * len(keys), dpi=120)
    ax = fig.subplots()
    for row, key in enumerate(keys):
        entry = summary["configs"][key]
        block = entry["metrics"]["return"]
        per_seed = [v for v in block["per_seed"] if v is not None]
        ax.scatter(
            per_seed,
            [row] * len(per_seed),
            color="tab:blue",
            alpha=0.7,
            zorder=3,
            label="per seed" if row == 0 else None,
        )
        if block["iqm"]["value"] is not None:
            ax.errorbar(
                [block["iqm"]["value"]],
                [row],
                xerr=[[block["iqm"]["value"] - block["iqm"]["low"]], [block["iqm"]["high"] - block["iqm"]["value"]]],
                fmt="D",
                color="black",
                capsize=4,
                zorder=4,
                label="IQM, 95% CI" if row == 0 else None,
            )
        if entry["heuristic_return"] is not None:
            ax.scatter(
                [entry["heuristic_return"]],
                [row],
                marker="|",
                s=300,
                color="tab:red",
                zorder=2,
                label="heuristic" if row == 0 else None,
            )
    ax.set_yticks(range(len(keys)), [k if len(k) < 40 else k[:37] + "..." for k in keys])
    ax.set_xlabel("mean return on the held-out sections")
    ax.set_title("Seed spread per config")
    ax.grid(axis="x", alpha=0.3)
    ax.set_ylim(-0.6, len(keys) + 0.4)  # headroom for the legend above the rows
    ax.legend(loc="upper center", ncol=3, fontsize=8, frameon=False)
    fig.tight_layout()
    save_png(fig, path)
