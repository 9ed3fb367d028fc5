"""Matplotlib figures without pyplot, saved atomically.

Library code draws on ``matplotlib.figure.Figure`` objects with an Agg canvas, so it never opens a
window nor touches pyplot's global state (a notebook keeps its own backend).  Matplotlib is
imported on the first figure, not with this module (it costs about 0.4 s, and a simulation that
draws nothing should not pay it).
"""
from __future__ import annotations

import os

from .files import atomic_path


def new_figure(**kw):
    """A figure with its own Agg canvas.

    Parameters
    ----------
    **kw
        Passed to ``matplotlib.figure.Figure`` (``figsize``, ``layout``, ...).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # 0.4 s: on the first figure
    from matplotlib.figure import Figure  # (as above)

    fig = Figure(**kw)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig, path, dpi=120):
    """Save ``fig`` atomically to ``path`` (format from the suffix, PNG without one).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    path : str or os.PathLike or None
        Output file; None saves nothing.
    dpi : int, optional
        Resolution.

    Returns
    -------
    matplotlib.figure.Figure
        ``fig``, for chaining.
    """
    if path is not None:
        fmt = os.path.splitext(os.fspath(path))[1].lstrip(".").lower() or "png"
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=dpi, format=fmt)
    return fig
