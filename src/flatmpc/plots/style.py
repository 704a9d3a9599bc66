"""Shared figure helpers: new figures or the caller's, and atomic PNG saving.

Every plot function of :mod:`flatmpc.plots` returns its :class:`~matplotlib.figure.Figure`.
It draws into a new figure, or into the caller's: ``ax=`` for a one-panel plot,
``fig=`` (an empty figure) for a plot of several panels. Given a ``path`` it also writes
the figure there as a PNG and closes it (the figure object stays usable). No backend is
chosen here: a notebook keeps its inline figures; the command line selects Agg.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
from matplotlib.axes import Axes
from matplotlib.figure import Figure

__all__ = ["LIMIT_STYLE", "finish", "new_axes", "new_figure", "plt", "save_figure"]

#: Line style of a limit drawn on a time plot.
LIMIT_STYLE = {"color": "tab:red", "linestyle": "--", "linewidth": 1.0}


def new_figure(fig: Figure | None = None, **kwargs: Any) -> Figure:
    """``fig`` if given, else a new figure made with ``kwargs`` (``figsize``, ...)."""
    return plt.figure(**kwargs) if fig is None else fig


def new_axes(ax: Axes | None = None, **kwargs: Any) -> tuple[Figure, Axes]:
    """``(ax.figure, ax)`` if ``ax`` is given, else a new figure with one axes."""
    if ax is None:
        return plt.subplots(**kwargs)
    return ax.figure, ax    # type: ignore[return-value]


def finish(fig: Figure, path: str | Path | None) -> Figure:
    """Save ``fig`` to ``path`` if one is given (:func:`save_figure`); return ``fig``."""
    if path is not None:
        save_figure(fig, path)
    return fig


def save_figure(fig: Figure, path: str | Path, dpi: int = 130) -> Path:
    """Write ``fig`` to ``path`` atomically (temporary file, then rename) and close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=path.suffix)
    os.close(fd)
    from flatmpc.formats.results import default_file_mode

    os.chmod(tmp, default_file_mode())
    try:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight")
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
        plt.close(fig)
    return path
