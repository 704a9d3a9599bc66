"""Shared figure helpers: the Agg backend and atomic PNG saving."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["plt", "save_figure", "LIMIT_STYLE"]

#: Line style of a limit drawn on a time plot.
LIMIT_STYLE = {"color": "tab:red", "linestyle": "--", "linewidth": 1.0}


def save_figure(fig: "plt.Figure", path: str | Path, dpi: int = 130) -> Path:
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
