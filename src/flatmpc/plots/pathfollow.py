"""Figures of the path-following modes: virtual time τ, closest-point time τ_c and the
speed factor α against time, for one flight or several side by side.

The flight itself is drawn by :func:`flatmpc.plots.flight.plot_flight_3d` (Fig. 8.9).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from flatmpc.sim.loop import SimResult
from flatmpc.plots.style import finish, new_figure
from matplotlib.figure import Figure

__all__ = ["plot_retiming", "plot_retiming_compare"]

_D_FLOOR = 1e-3     # m, lower end of the log axis of the distance

_COLOURS = ["tab:blue", "tab:green", "tab:orange", "tab:purple", "tab:brown"]


def _panels(axs: np.ndarray, result: SimResult, label: str, colour: str) -> None:
    t = result.t
    ax = axs[0]
    ok = np.isfinite(result.tau_c)
    every = bool(np.all(ok)) and np.array_equal(result.tau_c, result.tau)
    ax.plot(t, result.tau, color=colour, lw=1.3,
            label=f"{label} τ" + (" = τ_c (re-timed every step)" if every else ""))
    if not every and np.any(ok):
        ax.plot(t[ok], result.tau_c[ok], ".", color=colour, ms=2.0,
                label=f"{label} τ_c (steps that re-timed)")
    ax = axs[1]
    ax.plot(t, result.tau - t, color=colour, lw=1.2, label=label or None)
    ax = axs[2]
    ax.plot(t, result.alpha, color=colour, lw=1.0, label=label or None)
    d = result.extras.get("path_distance_m")
    if d is not None:
        axs[3].plot(t, np.maximum(d, _D_FLOOR), color=colour, lw=1.0, label=label or None)


def _finish(axs: np.ndarray, t_max: float, has_distance: bool) -> None:
    axs[0].plot([0.0, t_max], [0.0, t_max], color="0.6", lw=0.8, ls=":", label="τ = t (tracking)")
    axs[0].set_ylabel("virtual time [s]")
    axs[0].legend(fontsize=8, loc="upper left")
    axs[1].axhline(0.0, color="0.6", lw=0.8, ls=":")
    axs[1].set_ylabel("τ − t [s]\n(> 0: ahead of the clock)")
    axs[2].axhline(1.0, color="0.6", lw=0.8, ls=":")
    axs[2].set_ylabel("speed factor α")
    if has_distance:
        axs[3].set_yscale("log")
        axs[3].set_ylim(bottom=_D_FLOOR)
        axs[3].set_ylabel(f"distance to z(τ) [m]\n(floor {_D_FLOOR:g} m)")
    axs[-1].set_xlabel("time t [s]")
    for ax in axs[1:]:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc="best")
    for ax in axs:
        ax.grid(alpha=0.3)


def plot_retiming(result: SimResult, path: str | Path | None = None, title: str = "", *, fig: Figure | None = None) -> Figure:
    """τ (and τ_c where the step re-timed), τ − t, α and the distance to the reference
    point ``z(τ)`` (when recorded) against time, for one flight."""
    has_d = "path_distance_m" in result.extras
    fig = new_figure(fig, figsize=(10, 9 if has_d else 7))
    axs = fig.subplots(4 if has_d else 3, 1, sharex=True)
    _panels(axs, result, "", _COLOURS[0])
    _finish(axs, float(result.t[-1]) if result.steps else 1.0, has_d)
    if title:
        axs[0].set_title(title, fontsize=11)
    fig.tight_layout()
    return finish(fig, path)


def plot_retiming_compare(cases: Sequence[tuple[str, SimResult]], path: str | Path | None = None,
                          title: str = "", *, fig: Figure | None = None) -> Figure:
    """:func:`plot_retiming` for several flights (e.g. the modes) on the same axes."""
    has_d = any("path_distance_m" in r.extras for _, r in cases)
    fig = new_figure(fig, figsize=(10, 9 if has_d else 7))
    axs = fig.subplots(4 if has_d else 3, 1, sharex=True)
    t_max = 1.0
    for i, (label, res) in enumerate(cases):
        _panels(axs, res, label, _COLOURS[i % len(_COLOURS)])
        if res.steps:
            t_max = max(t_max, float(res.t[-1]))
    _finish(axs, t_max, has_d)
    if title:
        axs[0].set_title(title, fontsize=11)
    fig.tight_layout()
    return finish(fig, path)
