"""Figures of a reference trajectory, like the chapter's Figs. 8.6 and 8.7."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flatmpc.settings.limits import Limits
from flatmpc.planning.trajectory import Trajectory
from flatmpc.plots.style import LIMIT_STYLE, finish, new_figure
from matplotlib.figure import Figure

__all__ = ["plot_reference_path", "plot_reference_inputs", "plot_reference_altitude"]


def _limited(ax, t: np.ndarray, y: np.ndarray, label: str, lo: float, hi: float) -> None:
    """One panel: ``y(t)`` with its limits ``lo``, ``hi`` drawn and both kept in view."""
    ax.plot(t, y, color="tab:blue", lw=1.2)
    ax.axhline(lo, **LIMIT_STYLE)
    ax.axhline(hi, **LIMIT_STYLE, label="limit")
    pad = 0.08 * (hi - lo)
    ax.set_ylim(min(lo, y.min()) - pad, max(hi, y.max()) + pad)
    ax.set_ylabel(label)


def plot_reference_path(traj: Trajectory, path: str | Path | None = None, title: str = "Reference trajectory", *, fig: Figure | None = None) -> Figure:
    """Fig. 8.6: the path through the waypoints (east on the horizontal axis, north up)
    with heading arrows, and the heading angle against time."""
    t = np.linspace(traj.t0, traj.tf, 2000)
    x = traj.state(t)
    fig = new_figure(fig, figsize=(12, 5.2))
    (ax, ax2) = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.2, 1]})
    ax.plot(x[:, 1], x[:, 0], color="tab:blue", lw=1.6, label="reference")
    wp = traj.waypoints
    ax.plot(wp[1:, 1], wp[1:, 0], "o", color="tab:red", ms=7, label="waypoints")
    ax.plot(wp[0, 1], wp[0, 0], "s", color="k", ms=7, label="start")
    for i, (n, e) in enumerate(wp[1:, :2]):
        ax.annotate(str(i), (e, n), textcoords="offset points", xytext=(6, 6), fontsize=9)
    ta = np.linspace(traj.t0, traj.tf, 24)
    xa = traj.state(ta)
    ax.quiver(xa[:, 1], xa[:, 0], np.sin(xa[:, 2]), np.cos(xa[:, 2]), angles="xy",
              scale=30, width=0.004, color="tab:green", label="heading")
    ax.set_xlabel("east y [m]")
    ax.set_ylabel("north x [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=9)
    ax.set_title(title)
    ax2.plot(t, np.degrees(x[:, 2]), color="tab:blue")
    ax2.plot(traj.waypoint_times, np.degrees(traj.state(traj.waypoint_times)[:, 2]), "o",
             color="tab:red", ms=5, label="waypoint times")
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("heading Ψ [deg] (unwrapped, from north toward east)")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=9)
    ax2.set_title("Heading")
    return finish(fig, path)


def plot_reference_inputs(traj: Trajectory, limits: Limits, path: str | Path | None = None, *, fig: Figure | None = None) -> Figure:
    """Fig. 8.7: airspeed and bank angle and their derivatives, with the limits drawn."""
    t = np.linspace(traj.t0, traj.tf, 3000)
    u = traj.input(t)
    du = traj.input_rate(t)
    fig = new_figure(fig, figsize=(12, 6.5))
    axs = fig.subplots(2, 2, sharex=True)
    rows = [
        (axs[0, 0], u[:, 0], "airspeed v_a [m/s]", (limits.airspeed_min, limits.airspeed_max)),
        (axs[0, 1], u[:, 1], "bank Φ [rad]", (-limits.bank, limits.bank)),
        (axs[1, 0], du[:, 0], "dv_a/dt [m/s²]", (-limits.airspeed_rate, limits.airspeed_rate)),
        (axs[1, 1], du[:, 1], "dΦ/dt [rad/s]", (-limits.bank_rate, limits.bank_rate)),
    ]
    for ax, y, label, (lo, hi) in rows:
        _limited(ax, t, y, label, lo, hi)
        ax.grid(alpha=0.3)
        for tw in traj.waypoint_times[1:]:
            ax.axvline(tw, color="0.7", lw=0.6, zorder=0)
    axs[0, 1].legend(loc="upper right", fontsize=9)
    axs[1, 0].set_xlabel("t [s]")
    axs[1, 1].set_xlabel("t [s]")
    fig.suptitle("Reference inputs and their rates (grey lines: waypoint times)")
    fig.tight_layout()
    return finish(fig, path)


def plot_reference_altitude(traj: Trajectory, limits: Limits, path: str | Path | None = None, *, fig: Figure | None = None) -> Figure:
    """The altitude profile ``h(t)`` through the waypoints' altitudes, and its climb rate and
    vertical acceleration with their limits (a reference that changes altitude)."""
    t = np.linspace(traj.t0, traj.tf, 3000)
    fig = new_figure(fig, figsize=(10, 8))
    axs = fig.subplots(3, 1, sharex=True)
    axs[0].plot(t, traj.altitude_at(t), color="tab:blue", lw=1.4, label="h(t)")
    wp = np.asarray(traj.waypoints, float)
    if wp.shape[1] > 2:
        axs[0].plot(traj.waypoint_times, wp[:, 2], "o", color="tab:red", ms=6, label="waypoints")
    axs[0].set_ylabel("altitude h [m]")
    axs[0].legend(loc="best", fontsize=9)
    rows = [(axs[1], traj.altitude_at(t, 1), "climb rate dh/dt [m/s]",
             (-limits.sink_rate, limits.climb_rate)),
            (axs[2], traj.altitude_at(t, 2), "vertical accel. d²h/dt² [m/s²]",
             (-limits.vertical_accel, limits.vertical_accel))]
    for ax, y, label, (lo, hi) in rows:
        _limited(ax, t, y, label, lo, hi)
    axs[1].legend(loc="upper right", fontsize=9)
    for ax in axs:
        ax.grid(alpha=0.3)
        for tw in traj.waypoint_times[1:]:
            ax.axvline(tw, color="0.7", lw=0.6, zorder=0)
    axs[2].set_xlabel("t [s]")
    fig.suptitle("Reference altitude (grey lines: waypoint times)")
    fig.tight_layout()
    return finish(fig, path)
