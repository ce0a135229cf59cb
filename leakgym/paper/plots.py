"""Figures of the paper's reproductions: Fig. 5 and the Table I fits, as PNG files."""

from __future__ import annotations

import math

from ..figures import new_figure, save_png
from .experiments import FIG5_PANELS, Fig5Result
from .identification import Table1Result


def save_figure_atomic(fig, path) -> str:
    """Write ``fig`` as a 120 dpi PNG to ``path`` atomically (:func:`leakgym.figures.save_png`);
    returns the absolute path."""
    return str(save_png(fig, path, dpi=120))


def _angle_label(phi: float) -> str:
    """TeX label of ``phi`` as a multiple of ``pi/4`` where it is one, else degrees."""
    from fractions import Fraction

    quarters = phi / (math.pi / 4)
    if abs(quarters - round(quarters)) > 1e-9:
        return f"{math.degrees(phi):.1f}^\\circ"
    q = Fraction(int(round(quarters)), 4)
    if q == 0:
        return "0"
    num = "" if q.numerator == 1 else str(q.numerator)
    return f"{num}\\pi" + ("" if q.denominator == 1 else f"/{q.denominator}")


def plot_fig5(result: Fig5Result, path) -> str:
    """Fig. 5 as a PNG: panels [a]-[h], ``y1`` black dashed, ``y2`` red solid (as the paper)."""
    fig = new_figure(13.0, 5.5)
    axes = fig.subplots(2, 4, sharex=True, sharey=True)
    t_ms = 1e3 * result.t
    for i, ax in enumerate(axes.flat[: result.phi.size]):
        ax.plot(t_ms, result.nonlinear[i, :, 0], "k--", lw=1.2, label="$y_1$ (sensor A)")
        ax.plot(t_ms, result.nonlinear[i, :, 1], "r-", lw=1.2, label="$y_2$ (sensor B)")
        ax.axhline(0.0, color="0.7", lw=0.6)
        ax.set_title(f"[{FIG5_PANELS[i]}]  $\\phi = {_angle_label(result.phi[i])}$")
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time (ms)")
    for ax in axes[:, 0]:
        ax.set_ylabel("sensor force (N)")
    axes.flat[0].legend(loc="upper right", fontsize=8)
    fig.suptitle(
        "Impulses on the drum at $\\phi_i = i\\pi/4$ (nonlinear model): a distinct $(y_1, y_2)$ pair per angle"
    )
    fig.tight_layout()
    return save_figure_atomic(fig, path)


def plot_table1(result: Table1Result, path) -> str:
    """Sensor A's traces after the x and y impulses with their second-order fits, as PNG."""
    fig = new_figure(11.0, 4.0)
    axes = fig.subplots(1, 2, sharey=False)
    t_ms = 1e3 * result.t
    for ax, k, fit, axis, idx in ((axes[0], 0, result.fit_x, "x", 1), (axes[1], 1, result.fit_y, "y", 2)):
        ax.plot(t_ms, result.outputs[k, :, 0], "k-", lw=1.5, label="simulated $y_1$ (nonlinear)")
        ax.plot(
            t_ms,
            fit(result.t),
            "r--",
            lw=1.0,
            label=f"fit: $w_{{n,{idx}}}$={fit.wn:.2f} rad/s, $\\zeta_{idx}$={fit.zeta:.4f}",
        )
        ax.set_title(f"impulse about {axis}")
        ax.set_xlabel("time (ms)")
        ax.set_ylabel("sensor force (N)")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return save_figure_atomic(fig, path)
