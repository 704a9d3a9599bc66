"""The report of a sweep: ``DIR/report.md`` with PNG figures next to it.

:func:`summarise` reduces the rows of a runs table (:mod:`flatmpc.sweep`) to per-mode
statistics; :func:`write_report` draws them (:mod:`flatmpc.plots.sweep`), re-flies the
worst run of each mode to draw its path (flights are not stored), and writes the
Markdown. Statistics over "flown" runs use every run that did not raise
(``status = "ok"``), completed or not; the completion rate counts failed runs too.

The worst run of a mode is its run that did not complete with the largest path error
(rms), or, when every run completed, the run with the largest path error.
"""

from __future__ import annotations

import math
import os
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flatmpc.sweep import Run, SweepSpec, expand_runs, fly, select_rows
from flatmpc.planning.trajectory import Trajectory

__all__ = ["summarise", "worst_runs", "write_report", "FIGURES"]

#: File names of the report's figures.
FIGURES = {"wind": "error_vs_wind.png", "direction": "error_vs_direction.png",
           "completion": "completion.png", "solve": "solve_times.png",
           "worst": "worst_flights.png"}


def _q(v: Sequence[float]) -> tuple[float, float, float]:
    a = np.asarray([x for x in v if x is not None and math.isfinite(x)], float)
    if not a.size:
        return (math.nan,) * 3  # type: ignore[return-value]
    q = np.percentile(a, [25, 50, 75])
    return float(q[0]), float(q[1]), float(q[2])


def summarise(rows: Sequence[dict[str, Any]], modes: Sequence[str]) -> dict[str, Any]:
    """Per-mode statistics of the rows of a runs table.

    Returns
    -------
    dict
        ``"table"``: mode → summary numbers (runs, failed, completed, completion rate,
        path error and waypoint-miss quartiles, solve-time medians); ``"wind"``: the
        input of :func:`~flatmpc.plots.sweep.plot_error_vs_wind`; ``"direction"`` and
        ``"calm"``: of :func:`~flatmpc.plots.sweep.plot_error_vs_direction`;
        ``"completion"``: of :func:`~flatmpc.plots.sweep.plot_completion`; ``"solve"``:
        of :func:`~flatmpc.plots.sweep.plot_solve_times`.
    """
    table: dict[str, dict[str, Any]] = {}
    wind: dict[str, dict[str, Any]] = {}
    direction: dict[str, dict[float, tuple[np.ndarray, np.ndarray]]] = {}
    calm: dict[str, float] = {}
    completion: dict[str, tuple[int, int, int]] = {}
    solve: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for m in modes:
        rm = [r for r in rows if r["mode"] == m]
        ok = [r for r in rm if r["status"] == "ok"]
        n_fail = len(rm) - len(ok)
        n_comp = sum(1 for r in ok if r["completed"])
        completion[m] = (n_comp, len(ok) - n_comp, n_fail)
        pe = _q([r["path_error_rms_m"] for r in ok])
        wm = _q([r["max_waypoint_miss_m"] for r in ok])
        table[m] = {"runs": len(rm), "failed": n_fail, "completed": n_comp,
                    "completion_rate": n_comp / len(rm) if rm else math.nan,
                    "path_error_rms_m": pe, "max_waypoint_miss_m": wm,
                    "path_error_max_m": _q([r["path_error_max_m"] for r in ok])[1],
                    "solve_ms_median": _q([r["solve_ms_median"] for r in ok])[1],
                    "solve_ms_p99": _q([r["solve_ms_p99"] for r in ok])[1],
                    "solver_failures": int(sum(r["solver_failures"] or 0 for r in ok))}
        if not ok:
            continue
        speeds = sorted({r["wind_speed_mps"] for r in ok})
        qs = {k: [_q([r[c] for r in ok if r["wind_speed_mps"] == s]) for s in speeds]
              for k, c in (("path", "path_error_rms_m"), ("miss", "max_waypoint_miss_m"))}
        wind[m] = {"speed": np.array(speeds),
                   "n": np.array([sum(1 for r in ok if r["wind_speed_mps"] == s) for s in speeds]),
                   **{k: tuple(np.array([q[i] for q in v]) for i in range(3)) for k, v in qs.items()}}
        direction[m] = {}
        for s in speeds:
            sel = [r for r in ok if r["wind_speed_mps"] == s]
            if s == 0:
                calm[m] = _q([r["path_error_rms_m"] for r in sel])[1]
                continue
            dirs = sorted({r["wind_from_deg"] for r in sel})
            med = [_q([r["path_error_rms_m"] for r in sel if r["wind_from_deg"] == d])[1] for d in dirs]
            direction[m][s] = (np.array(dirs), np.array(med))
        solve[m] = (np.array([r["solve_ms_median"] for r in ok], float),
                    np.array([r["solve_ms_p99"] for r in ok], float))
    return {"table": table, "wind": wind, "direction": direction, "calm": calm,
            "completion": completion, "solve": solve}


def worst_runs(rows: Sequence[dict[str, Any]], modes: Sequence[str]) -> dict[str, dict[str, Any]]:
    """The worst flown run of each mode (module docstring), mode → row."""
    out = {}
    for m in modes:
        ok = [r for r in rows if r["mode"] == m and r["status"] == "ok"
              and r["path_error_rms_m"] is not None and math.isfinite(r["path_error_rms_m"])]
        if ok:
            out[m] = max(ok, key=lambda r: (not r["completed"], r["path_error_rms_m"]))
    return out


def _f(v: Any, nd: int = 2) -> str:
    """``nd`` decimals; two significant digits below 0.1 (millimetre errors stay visible)."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if v != 0 and abs(v) < 0.1:
        return f"{v:.2g}"
    return f"{v:.{nd}f}"


def _iqr(q: tuple[float, float, float], nd: int = 2) -> str:
    return f"{_f(q[1], nd)} [{_f(q[0], nd)}, {_f(q[2], nd)}]"


def _timing_line(rows: Sequence[dict[str, Any]]) -> str:
    wall = [r["run_wall_s"] for r in rows if r.get("run_wall_s")]
    share = [r["run_cpu_s"] / r["run_wall_s"] for r in rows
             if r.get("run_wall_s") and r.get("run_cpu_s") is not None]
    if not wall:
        return "- wall time per run: –"
    line = f"- wall time per run: median {np.median(wall):.2f} s"
    if share:
        q = float(np.median(share))
        line += f", CPU/wall median {q:.2f}"
        if q < 0.9:
            line += (" (the workers shared their cores with other processes: wall and solve "
                     "times are inflated)")
    return line


def write_report(out_dir: str | os.PathLike[str], spec: SweepSpec, trajectory: Trajectory,
                 rows: Sequence[dict[str, Any]] | None = None, *, resimulate: bool = True,
                 command: str | None = None) -> Path:
    """Write ``out_dir/report.md`` and its figures for the runs of ``spec``.

    Parameters
    ----------
    out_dir : path
        The sweep's directory (holds ``runs.csv``).
    spec : SweepSpec
    trajectory : Trajectory
        The reference the runs flew (cut to ``spec.duration_s``).
    rows : sequence of dict, optional
        Rows of the runs table; default read from ``out_dir/runs.csv``. Only the rows of
        ``spec``'s runs are reported (a table shared by several sweeps is fine).
    resimulate : bool
        Re-fly the worst run of each mode and draw its path (else no flight figure).
    command : str, optional
        The command line, quoted in the report.

    Returns
    -------
    Path
        The report file.
    """
    from flatmpc.formats.results import atomic_write_text, provenance
    from flatmpc.plots import sweep as P
    from flatmpc.sweep import read_runs

    out = Path(out_dir)
    runs = expand_runs(spec, trajectory)
    if rows is None:
        rows = read_runs(out / "runs.csv")
    rows = select_rows(rows, runs)
    by_id: dict[str, Run] = {r.run_id: r for r in runs}
    modes = list(spec.modes)
    s = summarise(rows, modes)
    sc = spec.scenario
    title = f"{sc.name}, {spec.plant}"
    md: list[str] = [f"# Sweep report: {sc.name}", ""]
    if command:
        md += ["```", command, "```", ""]
    winds = ", ".join(f"{v:g}" for v in spec.wind_speeds)
    dirs = ", ".join(f"{v:g}" for v in spec.wind_from_deg)
    n_fail = sum(1 for r in rows if r["status"] == "failed")
    md += [
        f"- scenario **{sc.name}** ({sc.source}), plant **{spec.plant}**, modes {', '.join(modes)}",
        f"- wind speeds [m/s]: {winds}; wind from [deg]: {dirs} (no wind flown once)",
        (f"- gusts: {', '.join(spec.gusts)}; seeds per gusty case: {spec.seeds}; starts: "
         f"{', '.join(st.name for st in spec.starts)}"),
        (f"- reference: {trajectory.length:.0f} m in {trajectory.duration:.1f} s"
         + (f" (the first {spec.duration_s:g} s of the mission)" if spec.duration_s else "")),
        (f"- runs: {len(rows)} of {len(runs)} in the table, {n_fail} failed (raised)"
         + ("" if len(rows) == len(runs) else " — **the sweep is incomplete**")),
        _timing_line(rows),
        f"- written by {provenance()}",
        "",
        ("Metrics as defined in `flatmpc.sim.metrics`; statistics over the runs that did not raise. "
         "Quartiles are written as median [25 %, 75 %]."),
        "",
        ("| mode | runs | failed | completed | path error rms [m] | max waypoint miss [m] "
         "| median solve [ms] | p99 solve [ms] | solver fallbacks |"),
        "|---|---:|---:|---:|---|---|---:|---:|---:|",
    ]
    for m in modes:
        t = s["table"][m]
        rate = "–" if not t["runs"] else f"{100 * t['completion_rate']:.0f} %"
        md.append(f"| {m} | {t['runs']} | {t['failed']} | {rate} | {_iqr(t['path_error_rms_m'])} "
                  f"| {_iqr(t['max_waypoint_miss_m'])} | {_f(t['solve_ms_median'], 3)} "
                  f"| {_f(t['solve_ms_p99'], 3)} | {t['solver_failures']} |")
    md.append("")

    def fig(key: str, caption: str) -> None:
        md.extend([f"## {caption}", "", f"![{caption}]({FIGURES[key]})", ""])

    if s["wind"]:
        P.plot_error_vs_wind(s["wind"], out / FIGURES["wind"], title)
        fig("wind", "Path error and waypoint miss against wind speed")
        md.extend([("Median per wind speed over directions, gusts, seeds and starts; band and "
                    "whiskers: interquartile range."), ""])
    if any(s["direction"].values()):
        P.plot_error_vs_direction({m: v for m, v in s["direction"].items()}, s["calm"],
                                  out / FIGURES["direction"], title)
        fig("direction", "Path error against wind direction")
    P.plot_completion(s["completion"], out / FIGURES["completion"], f"completion rate, {title}")
    fig("completion", "Completion rate")
    md.extend([("Completed: the run reached the end of the reference within 50 m of the last "
                "waypoint; not completed: it stopped early (time limit, plant envelope); failed: "
                "the run raised (see below)."), ""])
    if s["solve"]:
        P.plot_solve_times(s["solve"], out / FIGURES["solve"], 1e3 * sc.controller.Te)
        fig("solve", "Solve-time distribution")

    worst = worst_runs(rows, modes)
    if worst:
        md.extend(["## Worst run of each mode", "",
                   "| mode | run id | conditions | completed | path error rms [m] | max waypoint miss [m] |",
                   "|---|---|---|---|---:|---:|"])
        cases = []
        for m, r in worst.items():
            run = by_id[r["run_id"]]
            md.append(f"| {m} | `{r['run_id']}` | {run.label()} "
                      f"| {'yes' if r['completed'] else 'no (' + str(r['end']) + ')'} "
                      f"| {_f(r['path_error_rms_m'])} | {_f(r['max_waypoint_miss_m'])} |")
            if resimulate:
                try:
                    res, _ = fly(run, sc, trajectory)
                except Exception as e:  # noqa: BLE001 - the table row stays; only the figure lacks it
                    md.append(f"| | | re-flying failed: {type(e).__name__}: {e} | | | |")
                    continue
                gap = (float(np.hypot(*(res.y[-1, :2] - np.asarray(trajectory.waypoints)[-1, :2])))
                       if res.steps else math.nan)
                gusts = "no gusts" if run.gusts == "none" else f"{run.gusts} gusts #{run.seed}"
                how = ("completed" if r["completed"] else
                       f"NOT completed ({r['end']}, {gap:.0f} m from the last waypoint)")
                cap = (f"{run.wind.label()}, {gusts}, start {run.start}\n"
                       f"path error rms {r['path_error_rms_m']:.3g} m\n{how}")
                cases.append((m, cap, res))
        md.append("")
        if cases:
            P.plot_worst_flights(cases, trajectory, out / FIGURES["worst"])
            md.extend([f"![worst runs]({FIGURES['worst']})", ""])

    failed = [r for r in rows if r["status"] == "failed"]
    if failed:
        md.extend(["## Failed runs", "", "| count | mode | error | example run id |", "|---:|---|---|---|"])
        groups = Counter((r["mode"], r["error"]) for r in failed)
        for (m, err), k in groups.most_common(20):
            ex = next(r["run_id"] for r in failed if r["mode"] == m and r["error"] == err)
            md.append(f"| {k} | {m} | {err.replace('|', '/')} | `{ex}` |")
        md.append("")
    path = out / "report.md"
    atomic_write_text(path, "\n".join(md))
    return path
