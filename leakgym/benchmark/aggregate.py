"""Aggregate leaderboard rows across training seeds with rliable's metrics and bootstrap intervals.

Each row gives one run's mean return over the protocol's sections. Its normalised score
places it between two anchors measured on the same sections:

.. math:: s = (R - R_\\mathrm{low}) / (R_\\mathrm{high} - R_\\mathrm{low}),

0 for the ``low`` anchor (default: the heuristic, the best hand policy on the
constant-speed front's side) and 1 for the ``high`` anchor (default: the privileged
oracle). Per agent, over its training seeds (the runs of rliable's one-task
``(runs, 1)`` score matrix):

* ``return_iqm``: interquartile mean of the runs' mean returns
  (``rliable.metrics.aggregate_iqm``);
* ``score_iqm`` and ``score_mean``: the same, and the mean, of the normalised scores
  (``rliable.metrics.aggregate_mean``);
* ``score_median``: the median seed's score, the fraction of the low-to-high gap it
  closes (``numpy.median``: rliable's median is over tasks, and there is one);
* ``optimality_gap``: :math:`1 - \\overline{\\min(s, 1)}`, the shortfall from the
  oracle (``rliable.metrics.aggregate_optimality_gap``, gamma 1);
* ``probability_of_improvement``: :math:`P(s > s_\\mathrm{low})` against the low
  anchor's runs, Mann-Whitney (``rliable.metrics.probability_of_improvement``); against a
  deterministic baseline with one run it is the fraction of seeds above it (ties 1/2);
* ``runs_above_low``: how many seeds beat the low anchor's return, and
  ``fraction_above_low`` that count over the runs (no interval).

Each comes with a percentile bootstrap interval over runs (2000 resamples, 95 %): the
stratified bootstrap of rliable (``rliable.library.StratifiedBootstrap``) on one task,
which resamples the runs with replacement and, for the probability of improvement,
each agent's runs independently. It is performed by ``scipy.stats.bootstrap`` with an
explicit Generator: rliable 1.2's own bootstrap goes through ``arch``, which fails to
import with pandas 3 (arch 7) or no longer takes rliable's ``random_state`` (arch 8).
An agent with one run has no interval (None).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from rliable import metrics as rly
from scipy import stats

BOOTSTRAP_RESAMPLES = 2000
CONFIDENCE = 0.95
ESTIMATES = (
    "return_iqm",
    "score_iqm",
    "score_mean",
    "score_median",
    "optimality_gap",
    "probability_of_improvement",
)


def _matrix(values: np.ndarray) -> np.ndarray:
    """rliable's (runs, tasks) layout of one task."""
    return np.asarray(values, dtype=np.float64).reshape(-1, 1)


def _interval(
    statistic: Callable[..., float], samples: Sequence[np.ndarray], reps: int, confidence: float, rng
) -> tuple[float | None, float | None]:
    """Percentile bootstrap interval of ``statistic(*samples)``, each sample resampled on its own;
    samples of one run are held fixed (nothing to resample), and no interval without any."""
    free = [i for i, s in enumerate(samples) if s.size > 1]
    if not free:
        return None, None

    def on_free(*resampled):
        full = list(samples)
        for i, r in zip(free, resampled):
            full[i] = r
        return statistic(*full)

    result = stats.bootstrap(
        [samples[i] for i in free],
        on_free,
        n_resamples=reps,
        confidence_level=confidence,
        method="percentile",
        vectorized=False,
        paired=False,
        rng=rng,
    )
    low, high = result.confidence_interval
    return float(low), float(high)


def _estimate(statistic, samples, reps, confidence, rng) -> dict[str, float | None]:
    low, high = _interval(statistic, samples, reps, confidence, rng)
    return {"mean": float(statistic(*samples)), "low": low, "high": high}


def run_returns(rows: Sequence[dict[str, Any]]) -> dict[str, dict[int | None, float]]:
    """Mean episode return of each (agent, training seed), checking that every row shares one
    protocol and that no (agent, seed) appears twice."""
    if not rows:
        raise ValueError("no leaderboard rows to aggregate")
    protocol = rows[0]["protocol"]
    first = rows[0].get("path", rows[0]["agent"])
    out: dict[str, dict[int | None, float]] = {}
    for row in rows:
        where = row.get("path", row["agent"])
        if row["protocol"] != protocol:
            raise ValueError(
                f"row {where!r} was measured on protocol {row['protocol']} but {first!r} "
                f"on {protocol}: aggregate rows of one protocol only"
            )
        seeds = out.setdefault(row["agent"], {})
        if row["training_seed"] in seeds:
            raise ValueError(f"row {where!r}: agent {row['agent']!r} seed {row['training_seed']} appears twice")
        seeds[row["training_seed"]] = float(np.mean(row["episodes"]["return"]))
    return out


def aggregate(
    rows: Sequence[dict[str, Any]],
    *,
    low: str = "heuristic",
    high: str = "oracle",
    reps: int = BOOTSTRAP_RESAMPLES,
    confidence: float = CONFIDENCE,
    seed: int = 0,
) -> dict[str, Any]:
    """The aggregate of leaderboard ``rows`` (see the module docstring), per agent.

    Parameters
    ----------
    rows : sequence of dict
        Rows as :func:`leakgym.benchmark.protocol.read_rows` returns them, all of one protocol,
        including the ``low`` and ``high`` anchors' rows.
    low, high : str
        Agent names of the normalisation anchors (score 0 and 1).
    reps : int
        Bootstrap resamples.
    confidence : float
        Interval coverage.
    seed : int
        Seed of the bootstrap's Generator.

    Returns
    -------
    dict
        ``{"protocol", "anchors", "bootstrap", "agents": {name: {"runs", "seeds",
        "returns", "scores", "runs_above_low", "fraction_above_low", <each estimate>: {"mean", "low", "high"}}}}``.
    """
    if not (isinstance(reps, int) and reps >= 1):
        raise ValueError(f"reps must be a positive int, got {reps!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    returns = run_returns(rows)
    for role, name in (("low", low), ("high", high)):
        if name not in returns:
            raise ValueError(f"{role} anchor {name!r} has no row; agents with rows: {', '.join(sorted(returns))}")
    r_low = float(np.mean(list(returns[low].values())))
    r_high = float(np.mean(list(returns[high].values())))
    if not r_high > r_low:
        raise ValueError(
            f"the high anchor {high!r} (return {r_high:.3f}) must beat the low anchor {low!r} ({r_low:.3f})"
        )
    low_scores = (np.array(list(returns[low].values())) - r_low) / (r_high - r_low)
    rng = np.random.default_rng(seed)
    agents: dict[str, Any] = {}
    for name in sorted(returns):
        seeds = sorted(returns[name], key=lambda s: -1 if s is None else s)
        r = np.array([returns[name][s] for s in seeds])
        s = (r - r_low) / (r_high - r_low)
        entry: dict[str, Any] = {
            "runs": int(r.size),
            "seeds": seeds,
            "returns": r.tolist(),
            "scores": s.tolist(),
            "runs_above_low": int(np.sum(r > r_low)),
            "fraction_above_low": float(np.mean(r > r_low)),
        }
        entry["return_iqm"] = _estimate(lambda x: rly.aggregate_iqm(_matrix(x)), [r], reps, confidence, rng)
        entry["score_iqm"] = _estimate(lambda x: rly.aggregate_iqm(_matrix(x)), [s], reps, confidence, rng)
        entry["score_mean"] = _estimate(lambda x: rly.aggregate_mean(_matrix(x)), [s], reps, confidence, rng)
        entry["score_median"] = _estimate(np.median, [s], reps, confidence, rng)
        entry["optimality_gap"] = _estimate(
            lambda x: rly.aggregate_optimality_gap(_matrix(x), gamma=1.0), [s], reps, confidence, rng
        )
        entry["probability_of_improvement"] = _estimate(
            lambda x, y: rly.probability_of_improvement(_matrix(x), _matrix(y)), [s, low_scores], reps, confidence, rng
        )
        agents[name] = entry
    return {
        "protocol": rows[0]["protocol"],
        "anchors": {"low": low, "low_return": r_low, "high": high, "high_return": r_high},
        "bootstrap": {"resamples": reps, "confidence": confidence, "seed": seed, "method": "percentile, over runs"},
        "agents": agents,
    }


def _cell(e: dict[str, float | None], digits: int) -> str:
    if e["low"] is None:
        return f"{e['mean']:.{digits}f}"
    return f"{e['mean']:.{digits}f} [{e['low']:.{digits}f}, {e['high']:.{digits}f}]"


def format_aggregate(result: dict[str, Any]) -> str:
    """A fixed-width table of :func:`aggregate`'s estimates, one line per agent."""
    a = result["anchors"]
    head = ["agent", "runs", "> low", "IQM return", "IQM score", "median score", "optimality gap", "P(> low)"]
    lines = [head]
    for name, e in result["agents"].items():
        lines.append(
            [
                name,
                str(e["runs"]),
                f"{e['runs_above_low']} of {e['runs']}",
                _cell(e["return_iqm"], 2),
                _cell(e["score_iqm"], 2),
                _cell(e["score_median"], 2),
                _cell(e["optimality_gap"], 2),
                _cell(e["probability_of_improvement"], 2),
            ]
        )
    widths = [max(len(r[i]) for r in lines) for i in range(len(head))]
    text = ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in lines]
    text.insert(1, "  ".join("-" * w for w in widths))
    conf = round(100 * result["bootstrap"]["confidence"])
    text.append(
        f"score 0 = {a['low']} (return {a['low_return']:.2f}), 1 = {a['high']} (return {a['high_return']:.2f}); "
        f"[{conf} % percentile bootstrap over training seeds, {result['bootstrap']['resamples']} resamples]"
    )
    return "\n".join(text)


__all__ = ["BOOTSTRAP_RESAMPLES", "CONFIDENCE", "ESTIMATES", "aggregate", "format_aggregate", "run_returns"]
