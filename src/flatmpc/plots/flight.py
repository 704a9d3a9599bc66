"""Figures of closed-loop flights, like the chapter's Fig. 8.8, and errors/inputs in time.

Horizontal axes follow :mod:`flatmpc.plots.trajectory`: east ``y`` to the right, north
``x`` up; altitude is the measured ``h``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from flatmpc.settings.limits import Limits
from flatmpc.sim.metrics import path_distance
from flatmpc.sim.loop import SimResult
from flatmpc.planning.trajectory import Trajectory
from flatmpc.plots.style import LIMIT_STYLE, finish, new_figure
from matplotlib.figure import Figure

__all__ = ["plot_errors_inputs", "plot_flight_3d", "plot_flights_3d", "plot_altitude"]


def _metres(v: float) -> str:
    """A distance for a title: three significant digits below 10 m (errors are often mm)."""
    return f"{v:.3g} m" if abs(v) < 10 else f"{v:.0f} m"


def _error_title(d: np.ndarray) -> str:
    return f"path error rms {_metres(float(np.sqrt(np.nanmean(d ** 2))))}, max {_metres(float(np.nanmax(d)))}"


def _draw_3d(ax, result: SimResult, traj: Trajectory, title: str, colour: str) -> None:
    t = np.linspace(traj.t0, traj.tf, 3000)
    z = traj.flat(t)
    h = traj.altitude_at(t)
    y = result.y
    ax.plot(z[:, 1], z[:, 0], h, color="tab:blue", lw=1.2, label="reference")
    ax.plot(y[:, 1], y[:, 0], y[:, 3], color=colour, lw=1.6, ls="--", label="flown")
    ax.plot(y[:, 1], y[:, 0], np.zeros(len(y)), color="tab:purple", lw=1.0, ls="--",
            label="ground projection")
    wp = np.asarray(traj.waypoints, float)
    wh = wp[1:, 2] if wp.shape[1] > 2 else traj.altitude_at(traj.waypoint_times[1:])
    ax.scatter(wp[1:, 1], wp[1:, 0], wh, color="tab:red", s=30,
               depthshade=False, label="waypoints")
    ax.scatter([y[0, 1]], [y[0, 0]], [y[0, 3]], color="k", marker="s", s=30, depthshade=False,
               label="start")
    ax.set_xlabel("east y [m]")
    ax.set_ylabel("north x [m]")
    ax.set_zlabel("altitude [m]")
    top = max(float(np.max(y[:, 3])), float(np.max(h)))
    ax.set_zlim(0.0, 1.3 * top if top > 0 else 1.0)
    ax.view_init(elev=28, azim=-120)
    ax.set_title(title, fontsize=11)
    ax.legend(loc="upper left", fontsize=8)


def plot_flight_3d(result: SimResult, traj: Trajectory, path: str | Path | None = None,
                   title: str = "Flight", *, fig: Figure | None = None) -> Figure:
    """Fig. 8.8: the flown path in 3-D with its ground projection, the reference and the
    waypoints, next to a top view with the path error."""
    fig = new_figure(fig, figsize=(13, 5.6))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    _draw_3d(ax, result, traj, title, "tab:green")
    ax2 = fig.add_subplot(1, 2, 2)
    t = np.linspace(traj.t0, traj.tf, 3000)
    z = traj.flat(t)
    ax2.plot(z[:, 1], z[:, 0], color="tab:blue", lw=1.2, label="reference")
    ax2.plot(result.y[:, 1], result.y[:, 0], color="tab:green", lw=1.2, ls="--", label="flown")
    wp = np.asarray(traj.waypoints, float)
    ax2.plot(wp[1:, 1], wp[1:, 0], "o", color="tab:red", ms=6, label="waypoints")
    ax2.plot(result.y[0, 1], result.y[0, 0], "s", color="k", ms=6, label="start")
    ax2.set_xlabel("east y [m]")
    ax2.set_ylabel("north x [m]")
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.grid(alpha=0.3)
    d = path_distance(traj, result.y[:, :2], extend_end=True)    # as the metric
    ax2.set_title(f"top view: {_error_title(d)}", fontsize=11)
    ax2.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return finish(fig, path)


def plot_flights_3d(cases: Sequence[tuple[str, SimResult]], traj: Trajectory,
                    path: str | Path | None = None, *, fig: Figure | None = None) -> Figure:
    """Fig. 8.8 a/b: several flights of the same reference side by side in 3-D."""
    n = len(cases)
    fig = new_figure(fig, figsize=(6.4 * n, 5.6))
    colours = ["tab:green", "tab:orange", "tab:cyan", "tab:olive"]
    for i, (label, res) in enumerate(cases):
        ax = fig.add_subplot(1, n, i + 1, projection="3d")
        d = path_distance(traj, res.y[:, :2], extend_end=True)   # as the metric
        _draw_3d(ax, res, traj, f"{label}\n{_error_title(d)}", colours[i % len(colours)])
    fig.tight_layout()
    return finish(fig, path)


def plot_errors_inputs(result: SimResult, traj: Trajectory, limits: Limits,
                       path: str | Path | None = None, title: str = "", *, fig: Figure | None = None) -> Figure:
    """Errors (path, tracking, heading) and commanded inputs and their rates against time,
    with the reference inputs and the limits drawn."""
    t = result.t
    y, u = result.y, result.u
    dpath = path_distance(traj, y[:, :2], extend_end=True)
    dtrack = np.hypot(*(y[:, :2] - result.x_ref[:, :2]).T)
    used_x = result.extras.get("x_ref_used")
    used_u = result.extras.get("u_ref_used")
    xr_psi = used_x[:, 2] if used_x is not None else result.x_ref[:, 2]
    dpsi = np.angle(np.exp(1j * (y[:, 2] - xr_psi)))
    fig = new_figure(fig, figsize=(13, 8.5))
    axs = fig.subplots(3, 2, sharex=True)
    ax = axs[0, 0]
    ax.plot(t, dpath, color="tab:blue", lw=1.1, label="path error (to the nearest path point)")
    ax.plot(t, dtrack, color="tab:orange", lw=1.0, label="tracking error (to x_ref(τ))")
    ax.set_ylabel("distance [m]")
    ax.set_yscale("symlog", linthresh=0.01)         # linear below 1 cm, log above
    ax.legend(fontsize=8, loc="upper left")
    ax = axs[0, 1]
    dpsi_deg = np.degrees(dpsi)
    ax.plot(t, dpsi_deg, color="tab:blue", lw=1.0)
    # the first steps fly before the wind estimate exists (their reference is the no-wind
    # one, the vehicle is crabbed): keep them from setting the scale
    settled = np.abs(dpsi_deg[10:]) if dpsi_deg.size > 20 else np.abs(dpsi_deg)
    top = float(np.nanmax(settled)) if settled.size and np.isfinite(settled).any() else 0.0
    if top > 0 and np.nanmax(np.abs(dpsi_deg)) > 1.5 * top:
        ax.set_ylim(-1.3 * top, 1.3 * top)
        ax.text(0.02, 0.95, "first steps off scale (no wind estimate yet)", transform=ax.transAxes,
                fontsize=8, va="top")
    ax.set_ylabel("heading error Ψ − Ψ_ref [deg]" + ("\n(reference used: wind-aware)"
                                                     if used_x is not None else ""))
    ax = axs[1, 0]
    ax.plot(t, u[:, 0], color="tab:green", lw=1.2, label="commanded")
    ax.plot(t, result.u_ref[:, 0], color="tab:blue", lw=1.0, ls=":", label="reference (no wind)")
    if used_u is not None:
        ax.plot(t, used_u[:, 0], color="tab:orange", lw=1.0, ls="--", label="reference used")
    ax.axhline(limits.airspeed_min, **LIMIT_STYLE)
    ax.axhline(limits.airspeed_max, **LIMIT_STYLE, label="limit")
    ax.set_ylabel("airspeed v_a [m/s]")
    ax.legend(fontsize=8, loc="best")
    ax = axs[1, 1]
    ax.plot(t, u[:, 1], color="tab:green", lw=1.2, label="commanded")
    ax.plot(t, result.u_ref[:, 1], color="tab:blue", lw=1.0, ls=":", label="reference (no wind)")
    if used_u is not None:
        ax.plot(t, used_u[:, 1], color="tab:orange", lw=1.0, ls="--", label="reference used")
    ax.axhline(-limits.bank, **LIMIT_STYLE)
    ax.axhline(limits.bank, **LIMIT_STYLE, label="limit")
    ax.set_ylabel("bank Φ [rad]")
    ax.legend(fontsize=8, loc="best")
    if len(t) > 1:
        du = np.diff(u, axis=0) / result.Te
        tm = t[1:]
        for ax, col, lim, lab in ((axs[2, 0], 0, limits.airspeed_rate, "dv_a/dt [m/s²]"),
                                  (axs[2, 1], 1, limits.bank_rate, "dΦ/dt [rad/s]")):
            ax.plot(tm, du[:, col], color="tab:green", lw=0.9, label="commanded")
            ax.axhline(-lim, **LIMIT_STYLE)
            ax.axhline(lim, **LIMIT_STYLE, label="limit")
            ax.set_ylim(-1.3 * lim, 1.3 * lim)
            ax.set_ylabel(lab)
            ax.legend(fontsize=8, loc="lower right")
    for ax in axs.ravel():
        ax.grid(alpha=0.3)
    axs[2, 0].set_xlabel("t [s]")
    axs[2, 1].set_xlabel("t [s]")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return finish(fig, path)


def plot_altitude(result: SimResult, path: str | Path | None = None, title: str = "Altitude", *, fig: Figure | None = None) -> Figure:
    """Flown altitude against the reference's ``h_ref(τ)`` at each step's virtual time, and
    their difference (a run whose reference changes altitude: ``result.extras["h_ref"]``)."""
    h_ref = np.asarray(result.extras["h_ref"], float)
    fig = new_figure(fig, figsize=(10, 6.4))
    (ax, ax2) = fig.subplots(2, 1, sharex=True)
    ax.plot(result.t, h_ref, color="tab:blue", lw=1.4, label="reference h_ref(τ)")
    ax.plot(result.t, result.y[:, 3], color="tab:green", lw=1.2, ls="--", label="flown")
    ax.set_ylabel("altitude [m]")
    ax.legend(loc="best", fontsize=9)
    ax.set_title(title, fontsize=11)
    err = result.y[:, 3] - h_ref
    ax2.plot(result.t, err, color="tab:red", lw=1.0)
    ax2.set_ylabel("h − h_ref [m]")
    ax2.set_xlabel("t [s]")
    ax2.set_title(f"altitude error: max |h − h_ref| = {_metres(float(np.nanmax(np.abs(err))))}",
                  fontsize=11)
    for a in (ax, ax2):
        a.grid(alpha=0.3)
    fig.tight_layout()
    return finish(fig, path)
