"""Drawing a figure to compare what matplotlib puts on the page, for the report's drawing tests."""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from workbench.report.format import LINE_COLUMNS_PER_INCH


def render(draw, dpi: float = LINE_COLUMNS_PER_INCH, size: tuple[float, float] = (3.0, 2.0)) -> np.ndarray:
    """The pixels of a figure that ``draw(fig)`` fills, rendered by Agg."""
    fig = Figure(figsize=size, dpi=dpi)
    FigureCanvasAgg(fig)
    draw(fig)
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba()).copy()
