"""Off-screen matplotlib figures, drawn by Agg into RGB arrays (the writer lives in io.py).

pyplot is not used: a job has no window to manage, and choosing its backend for the whole
process (``matplotlib.use("Agg")`` on import) would take the point picker's window away.
"""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure


def figure(**kw) -> Figure:
    """A figure on an Agg canvas (``Figure``'s keywords: ``figsize``, ``dpi``, ...)."""
    fig = Figure(**kw)
    FigureCanvasAgg(fig)
    return fig


def to_rgb(fig: Figure) -> np.ndarray:
    """The figure drawn, ``(rows, cols, 3)`` uint8 RGB (on an Agg canvas if it has none yet)."""
    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    canvas.draw()
    return np.ascontiguousarray(np.asarray(canvas.buffer_rgba())[..., :3])
