"""Figures of a sweep (:mod:`flatmpc.sweep.report` computes the statistics, these draw them).

Every function takes plain per-mode statistics and writes one PNG. Horizontal flight
plots follow :mod:`flatmpc.plots.trajectory`: east ``y`` to the right, north ``x`` up.
Polar plots are compass roses: north up, angles clockwise, the angle being the direction
the wind blows FROM.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flatmpc.sim.loop import SimResult
from flatmpc.planning.trajectory import Trajectory
from flatmpc.plots.style import finish, new_axes, new_figure, plt
from matplotlib.axes import Axes
from matplotlib.figure import Figure

__all__ = ["mode_colours", "plot_error_vs_wind", "plot_error_vs_direction", "plot_completion",
           "plot_solve_times", "plot_worst_flights"]

_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
            "tab:pink", "tab:olive")

#: (q25, q50, q75) arrays over the x values.
Quartiles = tuple[np.ndarray, np.ndarray, np.ndarray]


def mode_colours(modes: Sequence[str]) -> dict[str, str]:
    """One fixed colour per mode, in the order given."""
    return {m: _COLOURS[i % len(_COLOURS)] for i, m in enumerate(modes)}


def _log_if_wide(ax: Any, values: np.ndarray) -> None:
    v = np.asarray(values, float)
    v = v[np.isfinite(v) & (v > 0)]
    if v.size and v.max() / max(v.min(), 1e-12) > 30:
        ax.set_yscale("log")


def plot_error_vs_wind(stats: Mapping[str, Mapping[str, Any]], path: str | Path | None = None,
                       title: str = "", *, fig: Figure | None = None) -> Figure:
    """Path error (rms) and largest waypoint miss against wind speed, one line per mode.

    Parameters
    ----------
    stats : mapping
        ``mode -> {"speed": (n,), "path": Quartiles, "miss": Quartiles, "n": (n,)}``:
        the median is drawn as a line, the interquartile range as a band (whiskers where
        a single speed leaves no band).
    """
    col = mode_colours(list(stats))
    fig = new_figure(fig, figsize=(12.5, 4.8))
    axs = fig.subplots(1, 2)
    panels = (("path", "path error, rms over the flight [m]"),
              ("miss", "largest waypoint miss [m]"))
    allv: dict[str, list[np.ndarray]] = {"path": [], "miss": []}
    for mode, s in stats.items():
        x = np.asarray(s["speed"], float)
        for ax, (key, _) in zip(axs, panels):
            q25, q50, q75 = (np.asarray(a, float) for a in s[key])
            ax.plot(x, q50, "o-", color=col[mode], lw=1.8, ms=5, label=f"{mode} (median)")
            if x.size > 1:
                ax.fill_between(x, q25, q75, color=col[mode], alpha=0.18, lw=0)
            ax.errorbar(x, q50, yerr=[np.maximum(q50 - q25, 0), np.maximum(q75 - q50, 0)],
                        fmt="none", ecolor=col[mode], elinewidth=1.0, capsize=3)
            allv[key] += [q25, q75]
    for ax, (key, lab) in zip(axs, panels):
        ax.set_xlabel("wind speed [m/s]")
        ax.set_ylabel(lab)
        _log_if_wide(ax, np.concatenate(allv[key]) if allv[key] else np.zeros(0))
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8, loc="best", title="band: 25–75 %", title_fontsize=8)
    axs[0].set_title("path error against wind speed")
    axs[1].set_title("waypoint miss against wind speed")
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return finish(fig, path)


def plot_error_vs_direction(stats: Mapping[str, Mapping[float, tuple[np.ndarray, np.ndarray]]],
                            calm: Mapping[str, float], path: str | Path | None = None, title: str = "", *, fig: Figure | None = None) -> Figure:
    """Compass roses of the median path error (rms) against the wind-from direction.

    Parameters
    ----------
    stats : mapping
        ``mode -> {wind speed -> (directions_deg (n,), median path error (n,))}``; one
        polar panel per mode, one closed line per wind speed (darker = stronger).
    calm : mapping
        ``mode -> median path error without wind`` (a dashed circle), where flown.
    """
    modes = list(stats)
    n = max(1, len(modes))
    ncol = min(n, 3)
    nrow = int(np.ceil(n / ncol))
    fig = new_figure(fig, figsize=(4.6 * ncol + 1.2, 4.6 * nrow + 0.4))
    speeds = sorted({sp for m in modes for sp in stats[m]})
    cmap = plt.get_cmap("viridis")
    shade = {sp: cmap(0.15 + 0.75 * i / max(1, len(speeds) - 1)) for i, sp in enumerate(speeds)}
    rmax = max([float(np.nanmax(v[1])) for m in modes for v in stats[m].values() if len(v[1])]
               + [v for v in calm.values() if np.isfinite(v)] + [1e-3])
    handles: dict[str, Any] = {}
    for i, mode in enumerate(modes):
        ax = fig.add_subplot(nrow, ncol, i + 1, projection="polar")
        ax.set_theta_zero_location("N")
        ax.set_theta_direction(-1)
        for sp, (d, e) in sorted(stats[mode].items()):
            th = np.radians(np.asarray(d, float))
            r = np.asarray(e, float)
            if th.size > 1:
                th, r = np.append(th, th[0]), np.append(r, r[0])
            (h,) = ax.plot(th, r, "o-", color=shade[sp], lw=1.6, ms=4)
            handles[f"{sp:g} m/s"] = h
        if mode in calm and np.isfinite(calm[mode]):
            tt = np.linspace(0, 2 * np.pi, 181)
            (h,) = ax.plot(tt, np.full(tt.size, calm[mode]), "--", color="0.35", lw=1.0)
            handles["no wind"] = h
        ax.set_ylim(0, 1.1 * rmax)
        ax.set_title(f"{mode}", fontsize=11, pad=14)
        ax.tick_params(labelsize=8)
        ax.set_rlabel_position(112.5)
    fig.legend(list(handles.values()), list(handles.keys()), loc="center right", fontsize=9,
               title="wind speed", title_fontsize=9)
    fig.suptitle((title + "\n" if title else "")
                 + "median path error rms [m] against the direction the wind blows FROM "
                 "(north up, clockwise)", fontsize=11)
    fig.tight_layout(rect=(0, 0, 0.86, 0.95))
    return finish(fig, path)


def plot_completion(counts: Mapping[str, tuple[int, int, int]], path: str | Path | None = None,
                    title: str = "", *, ax: Axes | None = None) -> Figure:
    """Completion rate per mode: stacked bars of completed / not completed / failed runs.

    Parameters
    ----------
    counts : mapping
        ``mode -> (completed, not completed, failed)`` run counts.
    """
    modes = list(counts)
    fig, ax = new_axes(ax, figsize=(8.5, 0.8 + 0.65 * max(1, len(modes))))
    y = np.arange(len(modes))
    parts = (("completed", "tab:green"), ("not completed", "tab:orange"),
             ("failed (raised)", "tab:red"))
    left = np.zeros(len(modes))
    tot = np.array([max(1, sum(counts[m])) for m in modes], float)
    for j, (lab, c) in enumerate(parts):
        w = np.array([counts[m][j] for m in modes], float) / tot * 100
        ax.barh(y, w, left=left, color=c, label=lab, height=0.6)
        for yi, (l0, wi) in enumerate(zip(left, w)):
            if wi >= 7:
                ax.text(l0 + wi / 2, yi, f"{wi:.0f} %", ha="center", va="center", fontsize=9,
                        color="white" if c != "tab:orange" else "black")
        left += w
    ax.set_yticks(y, [f"{m}  (n={int(sum(counts[m]))})" for m in modes])
    ax.invert_yaxis()
    ax.set_xlim(0, 100)
    ax.set_xlabel("share of runs [%]")
    ax.grid(alpha=0.3, axis="x")
    ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False)
    ax.set_title(title or "completion rate per mode")
    fig.tight_layout()
    return finish(fig, path)


def plot_solve_times(stats: Mapping[str, tuple[np.ndarray, np.ndarray]], path: str | Path | None = None,
                     Te_ms: float | None = None, title: str = "", *, ax: Axes | None = None) -> Figure:
    """Distribution over the runs of the per-run median and 99th-percentile solve times.

    Parameters
    ----------
    stats : mapping
        ``mode -> (solve_ms_median (n,), solve_ms_p99 (n,))`` over the runs.
    Te_ms : float, optional
        Control period [ms], drawn as the real-time budget.
    """
    modes = list(stats)
    col = mode_colours(modes)
    fig, ax = new_axes(ax, figsize=(max(6.5, 2.0 * len(modes) + 2.5), 4.8))
    data, pos, labels, colours = [], [], [], []
    for i, m in enumerate(modes):
        for k, lab in enumerate(("median", "p99")):
            d = np.asarray(stats[m][k], float)
            d = d[np.isfinite(d)]
            data.append(d if d.size else np.array([np.nan]))
            pos.append(3.0 * i + 1.1 * k)
            labels.append(f"{m}\n{lab}")
            colours.append(col[m])
    bp = ax.boxplot(data, positions=pos, widths=0.9, patch_artist=True, showfliers=True,
                    whis=(5, 95), flierprops={"markersize": 3})
    for j, (b, c) in enumerate(zip(bp["boxes"], colours)):
        b.set_facecolor(c)
        b.set_alpha(0.75 if j % 2 == 0 else 0.4)
        b.set_edgecolor("k")
    for med in bp["medians"]:
        med.set_color("k")
        med.set_linewidth(1.6)
    if Te_ms is not None:
        ax.axhline(Te_ms, color="tab:red", ls="--", lw=1.0, label=f"control period {Te_ms:g} ms")
    ax.set_xticks(pos, labels, fontsize=9)
    ax.set_yscale("log")
    ax.set_ylabel("optimisation time per step [ms]")
    ax.grid(alpha=0.3, axis="y", which="both")
    ax.legend(fontsize=8, loc="best")
    ax.set_title(title or "solve time per step over the runs: each run's median and 99th "
                 "percentile\n(box: 25–75 %, whiskers: 5–95 % of the runs)", fontsize=10.5)
    fig.tight_layout()
    return finish(fig, path)


def plot_worst_flights(cases: Sequence[tuple[str, str, SimResult]], trajectory: Trajectory,
                       path: str | Path | None = None, *, fig: Figure | None = None) -> Figure:
    """Top views of the worst run of each mode over the reference and its waypoints, each
    above its path error against time.

    Parameters
    ----------
    cases : sequence of (mode, caption, SimResult)
    trajectory : Trajectory
        The reference the runs followed.
    """
    from flatmpc.sim.metrics import path_distance

    n = max(1, len(cases))
    ncol = min(n, 3)
    nrow = int(np.ceil(n / ncol))
    fig = new_figure(fig, figsize=(6.2 * ncol, 7.4 * nrow))
    gs = fig.add_gridspec(2 * nrow, ncol, height_ratios=[3.2, 1.0] * nrow)
    t = np.linspace(trajectory.t0, trajectory.tf, 3000)
    z = trajectory.flat(t)
    wp = np.asarray(trajectory.waypoints, float)
    col = mode_colours([c[0] for c in cases])
    for i, (mode, caption, res) in enumerate(cases):
        r, c = divmod(i, ncol)
        ax = fig.add_subplot(gs[2 * r, c])
        ax.plot(z[:, 1], z[:, 0], color="0.35", lw=1.3, label="reference")
        ax.plot(res.y[:, 1], res.y[:, 0], color=col[mode], lw=1.5, ls="--", label="flown")
        ax.plot(wp[1:, 1], wp[1:, 0], "o", color="tab:red", ms=6, label="waypoints")
        ax.plot(res.y[0, 1], res.y[0, 0], "s", color="k", ms=6, label="start")
        ax.plot(res.y[-1, 1], res.y[-1, 0], "x", color="k", ms=8, mew=2, label="end")
        ax.set_xlabel("east y [m]")
        ax.set_ylabel("north x [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        ax.set_title(f"{mode}: {caption}", fontsize=9.5)
        ax2 = fig.add_subplot(gs[2 * r + 1, c])
        d = path_distance(trajectory, res.y[:, :2], extend_end=True) if res.steps else np.zeros(0)
        ax2.plot(res.t, d, color=col[mode], lw=1.1)
        ax2.set_xlabel("t [s]")
        ax2.set_ylabel("path error [m]")
        ax2.grid(alpha=0.3)
    fig.suptitle("worst run of each mode", fontsize=12)
    fig.tight_layout()
    return finish(fig, path)
