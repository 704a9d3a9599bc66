"""A map of a flight: longitude and latitude axes at the right aspect, with its altitude.

Positions are placed with :func:`flatmpc.geo.to_geodetic` at the trajectory's origin;
one degree of longitude is drawn ``cos(latitude)`` as long as one of latitude, so that
the map is true to shape at the origin's latitude (an equirectangular projection centred
there: over a mission of a few kilometres its scale error is below 1e-4).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.ticker import FuncFormatter

from flatmpc.geo import Origin, to_geodetic
from flatmpc.sim.loop import SimResult
from flatmpc.planning.trajectory import Trajectory
from flatmpc.plots.style import finish, new_figure
from matplotlib.figure import Figure

__all__ = ["plot_flight_map"]


def _scale_bar_m(span_m: float) -> float:
    """A round length near a fifth of ``span_m`` (1, 2 or 5 times a power of ten)."""
    raw = max(span_m / 5.0, 1.0)
    p = 10.0 ** math.floor(math.log10(raw))
    return max(m * p for m in (1.0, 2.0, 5.0) if m * p <= raw)


def plot_flight_map(result: SimResult, traj: Trajectory, path: str | Path | None = None,
                    title: str = "Flight", origin: Origin | None = None,
                    note: str | None = None, *, fig: Figure | None = None) -> Figure:
    """The reference, the flown track, the numbered waypoints and the home on a lon/lat map
    (top), and the altitude of both against the distance flown (bottom).

    Parameters
    ----------
    result : SimResult
        The flight (measured positions ``y[:, (0, 1, 3)]``).
    traj : Trajectory
        Its reference; its ``origin`` places the map unless ``origin`` is given.
    path : str or Path
        The PNG to write.
    title : str
        Title of the map.
    origin : Origin, optional
        Geodetic origin (default ``traj.origin``; one of the two is needed).
    note : str, optional
        A text box in the map's lower right corner (e.g. the flight's metrics: at a map's
        scale the flown track hides under the reference when it is within metres).
    """
    origin = origin if origin is not None else traj.origin
    if origin is None:
        raise ValueError("origin: the trajectory has no origin and none was given")
    t = np.linspace(traj.t0, traj.tf, 4000)
    ref = np.column_stack([traj.flat(t)[:, :2], traj.altitude_at(t)])
    y = result.y[np.all(np.isfinite(result.y[:, [0, 1, 3]]), axis=1)]
    fl = y[:, [0, 1, 3]]
    wp = np.asarray(traj.waypoints, float)
    wh = wp[:, 2] if wp.shape[1] > 2 else np.full(len(wp), traj.altitude)
    rlat, rlon, _ = to_geodetic(origin, ref[:, 0], ref[:, 1], ref[:, 2])
    flat_, flon, _ = to_geodetic(origin, fl[:, 0], fl[:, 1], fl[:, 2])
    wlat, wlon, _ = to_geodetic(origin, wp[:, 0], wp[:, 1], wh)

    fig = new_figure(fig, figsize=(9, 10.5))
    (ax, axh) = fig.subplots(2, 1, gridspec_kw={"height_ratios": [3.2, 1]})
    ax.plot(rlon, rlat, color="tab:blue", lw=2.4, alpha=0.55, label="reference", zorder=2)
    ax.plot(flon, flat_, color="tab:red", lw=1.1, ls="--", label="flown", zorder=3)
    ax.plot(wlon[1:], wlat[1:], "o", color="tab:red", mfc="white", mew=1.6, ms=9,
            label="waypoints", zorder=4)
    for i, (lo, la, h) in enumerate(zip(wlon[1:], wlat[1:], wh[1:])):
        ax.annotate(f"{i}  ({h:.0f} m)", (lo, la), textcoords="offset points", xytext=(8, 6),
                    fontsize=9, zorder=5,
                    bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.75})
    ax.plot(origin.lon_deg, origin.lat_deg, "*", color="k", ms=15, label="home (origin)", zorder=5)
    ax.plot(wlon[0], wlat[0], "s", color="tab:green", ms=8, mfc="none", mew=1.8,
            label=f"start ({wh[0]:.0f} m)", zorder=5)
    # limits of everything drawn, padded, then the aspect by the axes' box (fixed limits)
    lons = np.concatenate([rlon, flon, wlon, [origin.lon_deg]])
    lats = np.concatenate([rlat, flat_, wlat, [origin.lat_deg]])
    pad = 0.07 * max(float(np.ptp(lats)), float(np.ptp(lons)) * math.cos(math.radians(origin.lat_deg)),
                     1e-5)
    k = 1.0 / math.cos(math.radians(origin.lat_deg))
    x0, x1 = float(lons.min()) - pad * k, float(lons.max()) + pad * k
    y0, y1 = float(lats.min()) - pad, float(lats.max()) + pad
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect(k, adjustable="box")
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.4f}°"))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.4f}°"))
    ax.set_xlabel("longitude [deg east]")
    ax.set_ylabel("latitude [deg north]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=9, framealpha=0.85)
    ax.set_title(f"{title}\nhome {origin.lat_deg:.6f}°, {origin.lon_deg:.6f}°, "
                 f"{origin.alt_m:.0f} m AMSL (WGS-84); altitudes above home", fontsize=10)
    # a scale bar in metres at the lower left
    bar = _scale_bar_m(max(float(np.ptp(ref[:, 1])), float(np.ptp(ref[:, 0])), 1.0))
    deg_per_m = float(to_geodetic(origin, 0.0, 1000.0, 0.0)[1] - origin.lon_deg) / 1000.0
    bx, by = x0 + 0.05 * (x1 - x0), y0 + 0.05 * (y1 - y0)
    ax.plot([bx, bx + bar * deg_per_m], [by, by], color="k", lw=3, solid_capstyle="butt")
    ax.annotate(f"{bar:.0f} m", (bx + 0.5 * bar * deg_per_m, by), textcoords="offset points",
                xytext=(0, 5), ha="center", fontsize=9)
    if note:
        ax.text(0.98, 0.03, note, transform=ax.transAxes, ha="right", va="bottom", fontsize=8.5,
                bbox={"boxstyle": "round,pad=0.3", "fc": "white", "ec": "0.7", "alpha": 0.9})

    s_ref = traj.arc_length(t)
    axh.plot(s_ref / 1000.0, ref[:, 2], color="tab:blue", lw=2.4, alpha=0.55, label="reference")
    s_fl = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(fl[:, :2], axis=0).T))])
    axh.plot(s_fl / 1000.0, fl[:, 2], color="tab:red", lw=1.1, ls="--", label="flown")
    s_wp = traj.arc_length(traj.waypoint_times)
    axh.plot(s_wp[1:] / 1000.0, wh[1:], "o", color="tab:red", mfc="white", mew=1.6, ms=7)
    for i, (s, h) in enumerate(zip(s_wp[1:], wh[1:])):
        axh.annotate(str(i), (s / 1000.0, h), textcoords="offset points", xytext=(0, 7),
                     ha="center", fontsize=8)
    axh.set_xlabel("distance along the path [km]")
    axh.set_ylabel("altitude above home [m]")
    lo, hi = float(min(ref[:, 2].min(), fl[:, 2].min())), float(max(ref[:, 2].max(), fl[:, 2].max()))
    pad = max(5.0, 0.15 * (hi - lo))
    axh.set_ylim(lo - pad, hi + 2 * pad)
    axh.grid(alpha=0.3)
    axh.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return finish(fig, path)
