"""Reproduce the paper's system identification (Table I), Fig. 5 and observability analysis.

Everything here drives the physics core; nothing re-derives it. The package is split into
the experiments on the simulated drum (:mod:`.experiments`: impulse responses, Fig. 5, the
observability report), the identification of Table I (:mod:`.identification`), the figures
(:mod:`.plots`) and the command line (:mod:`.cli`); ``__all__`` lists their public names.

Command line::

    python -m leakgym.paper table1 [--plot PATH.png]
    python -m leakgym.paper fig5 --out PATH.png
    python -m leakgym.paper observability
"""

from __future__ import annotations

from .cli import main
from .experiments import (
    FIG5_ANGLES,
    FIG5_PANELS,
    Fig5Result,
    impulse_states,
    leak_impulses,
    linear_nonlinear_error,
    linear_outputs,
    nonlinear_outputs,
    observability_report,
    reproduce_fig5,
    simulate_linear,
    simulate_nonlinear,
)
from .identification import PAPER_K1, PAPER_K2, SecondOrderFit, Table1Result, reproduce_table1, second_order_fit
from .plots import plot_fig5, plot_table1, save_figure_atomic

__all__ = [
    "FIG5_ANGLES",
    "FIG5_PANELS",
    "PAPER_K1",
    "PAPER_K2",
    "Fig5Result",
    "SecondOrderFit",
    "Table1Result",
    "impulse_states",
    "leak_impulses",
    "linear_nonlinear_error",
    "linear_outputs",
    "main",
    "nonlinear_outputs",
    "observability_report",
    "plot_fig5",
    "plot_table1",
    "reproduce_fig5",
    "reproduce_table1",
    "save_figure_atomic",
    "second_order_fit",
    "simulate_linear",
    "simulate_nonlinear",
]
