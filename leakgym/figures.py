"""Matplotlib figures without pyplot: a new Agg-backed figure and its atomic PNG write.

Figures are built on ``matplotlib.figure.Figure`` with an Agg canvas, so no pyplot global
state or backend switching is involved, and written through :func:`leakgym.io.atomic.atomic_open`
(a temporary file in the same folder, then ``os.replace``), so a reader never sees a
half-written file.
"""

from __future__ import annotations

import os
from pathlib import Path
from .io.atomic import atomic_open


def new_figure(width: float, height: float, dpi: float | None = None, **kwargs):
    """A ``width`` x ``height`` inch figure on an Agg canvas; ``kwargs`` go to ``Figure``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=dpi, **kwargs)
    FigureCanvasAgg(fig)
    return fig


def save_png(fig, path: str | os.PathLike, dpi: float | str = "figure") -> Path:
    """Write ``fig`` as PNG to ``path`` atomically (the file's mode follows the umask).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : path
    dpi : float or "figure"
        Resolution of the PNG; ``"figure"`` uses the figure's own.

    Returns
    -------
    pathlib.Path
        The absolute path written.
    """

    path = Path(os.path.abspath(os.fspath(path)))
    with atomic_open(path, "wb") as handle:
        fig.savefig(handle, format="png", dpi=dpi)
    return path
