"""Text reports of an evaluation: the metrics table and the verdicts on the targets."""

from __future__ import annotations

from typing import Any

from leakgym.benchmark.metrics import METRICS

from .metrics import METRIC_LABELS
from .targets import SPEEDUP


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
