"""The Pareto figure: recall against effective speed of every evaluated policy, with intervals."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from leakgym.figures import new_figure, save_png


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
