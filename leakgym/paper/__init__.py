"""Reproduce the paper's system identification (Table I), Fig. 5 and observability analysis.

Everything here drives the physics core; nothing re-derives it. The package is split into
the experiments on the simulated drum (:mod:`.experiments`: impulse responses, Fig. 5, the
observability report), the identification of Table I (:mod:`.identification`), the figures
(:mod:`.plots`) and the command line (:mod:`.cli`); every public name is re-exported here.

Command line::

    python -m leakgym.paper table1 [--plot PATH.png]
    python -m leakgym.paper fig5 --out PATH.png
    python -m leakgym.paper observability
"""

from __future__ import annotations

from ..physics import linear
from ..physics.drum import drum_derivatives, sensor_forces
from ..physics.drum_params import PAPER_WN_PSI, PAPER_WN_THETA, PAPER_ZETA_PSI, PAPER_ZETA_THETA, DrumParams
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
    "PAPER_WN_PSI",
    "PAPER_WN_THETA",
    "PAPER_ZETA_PSI",
    "PAPER_ZETA_THETA",
    "DrumParams",
    "Fig5Result",
    "SecondOrderFit",
    "Table1Result",
    "drum_derivatives",
    "impulse_states",
    "leak_impulses",
    "linear",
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
    "sensor_forces",
    "simulate_linear",
    "simulate_nonlinear",
]
