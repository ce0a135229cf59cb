"""The leaderboard page: ``docs/leaderboard.md`` rendered from the row files of ``benchmarks/results/leaderboard``.

``python -m benchmarks.leaderboard`` rewrites the page; ``python -m benchmarks.report``
calls :func:`render_leaderboard` for the same text. Rows of one protocol make one table:
the metrics per agent (the mean over its training seeds, with their range), and the
aggregate across seeds by rliable (:mod:`leakgym.benchmark.aggregate`) where the
heuristic's and the oracle's rows are present.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

import numpy as np

from leakgym.benchmark.protocol import read_rows
from leakgym.io.atomic import atomic_open

ROOT = Path(__file__).resolve().parent.parent
ROWS = ROOT / "benchmarks" / "results" / "leaderboard"
PAGE = ROOT / "docs" / "leaderboard.md"
KIND_ORDER = {"baseline": 0, "trained": 1, "third-party": 2}

HOW_TO_ADD = """## How to add a row

Every row is one JSON file in `benchmarks/results/leaderboard/`, one per (agent, training
seed), written by `leakgym.benchmark.protocol.write_row` with the command, the commit and the machine
that produced it. Rows are compared only with rows of the same protocol.

- The baselines (constant-speed front, heuristic, privileged oracle):
  `python train.py benchmark --baselines`
- A policy trained by `train.py policy` (one row per training seed; repeat per run folder):
  `python train.py benchmark --policy runs/NAME --name NAME --training-seed SEED`
- The shipped policy: `python train.py benchmark --policy pretrained --name ppo-residual-leaknet`
- Any other agent, from Python (it needs nothing of leakgym's trainer):

  ```python
  from leakgym.benchmark.protocol import BenchmarkProtocol, evaluate_agent, leaderboard_row, write_row

  protocol = BenchmarkProtocol()                     # the recommended id, 200 sections, LeakNet
  results = evaluate_agent(policy, protocol, batched=True)  # policy(obs (N, D)) -> actions (N, 1)
  row = leaderboard_row("my-agent", results, protocol, training_seed=0, kind="third-party")
  write_row(row, "benchmarks/results/leaderboard")
  ```

  `policy` may also be a callable of one observation (`batched=False`) or an SB3 model (its
  `predict`). `examples/cleanrl_ppo.py` is a complete example, trained through `gym.make_vec`.

Then `python train.py benchmark --aggregate benchmarks/results/leaderboard` prints the
aggregate, and `python -m benchmarks.leaderboard` rewrites this page.
"""


def _fmt(value: float | None, digits: int) -> str:
    return "n/a" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def _est(e: dict[str, Any] | None, digits: int = 2) -> str:
    if e is None:
        return ""
    if e["low"] is None:
        return _fmt(e["mean"], digits)
    return f"{_fmt(e['mean'], digits)} [{_fmt(e['low'], digits)}, {_fmt(e['high'], digits)}]"


def _protocol_title(p: dict[str, Any]) -> str:
    last = p["first_seed"] + p["sections"] - 1
    return f"`{p['env_id']}`, {p['sections']} sections (seeds {p['first_seed']}-{last}), detector `{p['detector']}`"


def _table(rows: list[dict[str, Any]]) -> list[str]:
    from leakgym.benchmark.aggregate import aggregate

    by_agent: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        by_agent.setdefault(row["agent"], []).append(row)
    agg = None
    names = set(by_agent)
    if {"heuristic", "oracle"} <= names:
        agg = aggregate(rows)["agents"]
    order = sorted(by_agent, key=lambda n: (KIND_ORDER.get(by_agent[n][0]["kind"], 9), n))
    head = ["agent", "kind", "seeds", "return", "recall", "eff. speed m/s", "FA/km", "phi error deg"]
    if agg is not None:
        head += ["IQM return [95 % CI]", "IQM score [95 % CI]", "P(> heuristic)", "optimality gap"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name in order:
        group = by_agent[name]

        def metric(key, digits):
            values = [r["metrics"][key] for r in group if r["metrics"][key] is not None]
            if not values:
                return "n/a"
            if len(values) == 1:
                return _fmt(values[0], digits)
            return (
                f"{_fmt(float(np.mean(values)), digits)} ({_fmt(min(values), digits)} to {_fmt(max(values), digits)})"
            )

        kind = group[0]["kind"] + (", privileged" if group[0].get("privileged") else "")
        seeds = [r["training_seed"] for r in group]
        cells = [
            f"`{name}`",
            kind,
            "-" if seeds == [None] else str(len(seeds)),
            metric("return", 2),
            metric("recall", 3),
            metric("effective_speed_m_s", 3),
            metric("false_alarms_per_km", 1),
            metric("phi_mae_deg", 1),
        ]
        if agg is not None:
            e = agg[name]
            cells += [
                _est(e["return_iqm"]),
                _est(e["score_iqm"]),
                _est(e["probability_of_improvement"]),
                _est(e["optimality_gap"]),
            ]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def render_leaderboard(rows_dir: str | os.PathLike = ROWS) -> str:
    """The leaderboard page (Markdown) from the row files in ``rows_dir``."""
    rows_dir = Path(rows_dir)
    rows = read_rows([rows_dir]) if rows_dir.is_dir() else []
    out = [
        "# Leaderboard: speed policies on the benchmark protocol",
        "",
        "Generated by `python -m benchmarks.leaderboard` from the rows in `benchmarks/results/leaderboard/`;",
        "do not edit by hand.",
        "",
        "Each agent plays one episode on each held-out section of the protocol "
        "(`leakgym.benchmark.protocol.BenchmarkProtocol`): sections no training uses, the same for every agent. "
        "Metrics pool the episodes: mean return, recall (leaks found / leaks present), effective speed "
        "(pipe inspected per second of mission time), false alarms per km and the mean angle error of "
        "the found leaks. An agent with several training seeds shows the mean over seeds and their range.",
        "",
        "The aggregate across training seeds is rliable's (`leakgym.benchmark.aggregate`): the score of a "
        "run is its mean return normalised to 0 for the heuristic and 1 for the privileged oracle, "
        "`(R - R_heuristic) / (R_oracle - R_heuristic)`; IQM is the interquartile mean over seeds, "
        "P(> heuristic) the probability that a seed beats the heuristic, the optimality gap the mean "
        "shortfall from the oracle; intervals are 95 % percentile bootstraps over seeds.",
        "",
    ]
    if not rows:
        out += ["No rows yet.", ""]
    groups: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault(repr(sorted(row["protocol"].items())), []).append(row)
    for group in sorted(groups.values(), key=lambda g: -g[0]["protocol"]["sections"]):
        out += [f"## {_protocol_title(group[0]['protocol'])}", "", *_table(group), ""]
        commits = sorted({str(r.get("commit")) for r in group})
        out += [f"Rows measured at commit(s) {', '.join(f'`{c[:12]}`' for c in commits)}.", ""]
    out.append(HOW_TO_ADD)
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Render docs/leaderboard.md from the leaderboard rows.")
    parser.add_argument("--rows", default=os.fspath(ROWS), help="folder of row files")
    parser.add_argument("--out", default=os.fspath(PAGE), help="page to write")
    args = parser.parse_args(argv)
    text = render_leaderboard(args.rows)
    with atomic_open(args.out, "w") as handle:
        handle.write(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
