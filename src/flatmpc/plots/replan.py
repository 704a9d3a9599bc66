"""Figure of a replanned flight: every reference, the flown path, the replanning instants."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flatmpc.sim.loop import SimResult
from flatmpc.planning.trajectory import Trajectory
from flatmpc.plots.style import finish, new_figure
from matplotlib.figure import Figure

__all__ = ["plot_replanned_flight"]

_COLOURS = ["tab:blue", "tab:purple", "tab:olive", "tab:cyan", "tab:brown", "tab:pink"]


def plot_replanned_flight(result: SimResult, references: list[tuple[float, Trajectory, float]],
                          path: str | Path | None = None, title: str = "Replanned flight", *, fig: Figure | None = None) -> Figure:
    """Top view with each reference (the part flown solid, the abandoned rest dotted), the
    flown path, the points where a new reference took over, and the commanded inputs."""
    fig = new_figure(fig, figsize=(13, 5.6))
    (ax, ax2) = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.25, 1]})
    for r, (t_sw, tr, _) in enumerate(references):
        c = _COLOURS[r % len(_COLOURS)]
        end = references[r + 1][2] if r + 1 < len(references) else tr.tf
        tt = np.linspace(tr.t0, tr.tf, 2000)
        z = tr.flat(tt)
        used = tt <= end + 1e-9
        ax.plot(z[used, 1], z[used, 0], color=c, lw=1.5, label=f"reference {r}")
        if (~used).any():
            ax.plot(z[~used, 1], z[~used, 0], color=c, lw=1.0, ls=":", label=f"reference {r} (abandoned)")
        wp = tr.waypoints[1:]
        ax.plot(wp[:, 1], wp[:, 0], "o", color=c, mec="k", ms=6)
        if r:
            p0 = tr.flat(tr.t0)[0]
            ax.plot(p0[1], p0[0], "X", color="tab:red", ms=11, mec="k",
                    label="replanned here" if r == 1 else None)
            ax.annotate(f"t = {t_sw:.1f} s", (p0[1], p0[0]), textcoords="offset points",
                        xytext=(8, -12), fontsize=9)
    ax.plot(result.y[:, 1], result.y[:, 0], color="tab:green", lw=1.1, ls="--", label="flown")
    ax.plot(result.y[0, 1], result.y[0, 0], "s", color="k", ms=6, label="start")
    ax.set_xlabel("east y [m]")
    ax.set_ylabel("north x [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(title, fontsize=11)
    t = result.t
    ax2.plot(t, result.u[:, 1], color="tab:green", lw=1.1, label="bank command Φ [rad]")
    ax3 = ax2.twinx()
    ax3.plot(t, result.u[:, 0], color="tab:orange", lw=1.1, label="airspeed command [m/s]")
    for r, (t_sw, _, _) in enumerate(references[1:], start=1):
        ax2.axvline(t_sw, color="tab:red", lw=1.0, ls="--", label="switch" if r == 1 else None)
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("bank Φ [rad]")
    ax3.set_ylabel("airspeed v_a [m/s]")
    ax2.grid(alpha=0.3)
    h1, l1 = ax2.get_legend_handles_labels()
    h2, l2 = ax3.get_legend_handles_labels()
    ax2.legend(h1 + h2, l1 + l2, fontsize=8, loc="lower right")
    ax2.set_title("commands across the switch (rate-limited, continuous)", fontsize=11)
    fig.tight_layout()
    return finish(fig, path)
