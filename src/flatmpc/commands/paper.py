"""``flatmpc paper``: the chapter's Section 8.5, end to end, with figures and metrics.

Plans the reference (Figs. 8.6–8.7), then flies the paper's three cases on each plant:
trajectory tracking without wind (Fig. 8.8a), tracking with 5 m/s from the east
(Fig. 8.8b), and path following with 5 m/s from the east from (−30, −800, 150)
(Fig. 8.9); and, as a reproduction, the chapter's literal controller tuning
(``paper-literal``) in the two tracking cases. Cases run in parallel processes.
Writes ``DIR/summary.md`` (a table), ``DIR/metrics.json`` and the figures.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from flatmpc.errors import ScenarioError

__all__ = ["add_parser", "run", "CASES"]

#: (case id, title, scenario, mode, wind speed [m/s], wind from [deg], start from path_start)
CASES = (
    ("fig8_8a_tracking_nowind", "tracking, no wind", "paper", "tracking", 0.0, 0.0, False),
    ("fig8_8b_tracking_wind", "tracking, 5 m/s from the east", "paper", "tracking", 5.0, 90.0, False),
    ("fig8_9_path_wind", "path following, 5 m/s from the east, start (-30, -800)", "paper", "path",
     5.0, 90.0, True),
    ("literal_tracking_nowind", "chapter's literal tuning: tracking, no wind", "paper-literal",
     "tracking", 0.0, 0.0, False),
    ("literal_tracking_wind", "chapter's literal tuning: tracking, 5 m/s from the east",
     "paper-literal", "tracking", 5.0, 90.0, False),
)

_COLUMNS = ("completed", "max_waypoint_miss_m", "path_error_rms_m", "path_error_max_m",
            "tracking_error_rms_m", "flight_time_s", "solve_ms_median", "solve_ms_p99",
            "solver_failures", "rate_violation_max")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("paper", help="reproduce the chapter's Section 8.5 (figures + metrics)",
                       description=__doc__.split("\n\n")[1] if __doc__ else None)
    p.add_argument("--out", metavar="DIR", default="results/paper",
                   help="output directory (default results/paper)")
    p.add_argument("--plants", default="3dof,6dof",
                   help="comma list of plants from 3dof, 6dof, jsbsim (default 3dof,6dof)")
    p.add_argument("--aircraft", metavar="NAME|DIR", default="J3Cub",
                   help="the JSBSim aircraft of --plants jsbsim (default J3Cub, which flies the "
                        "paper's 18-25 m/s; the c172p is refused: too slow for it)")
    p.add_argument("--workers", type=int, default=None,
                   help="parallel processes (default: all cores, at most the number of cases)")
    p.add_argument("--no-literal", action="store_true",
                   help="skip the chapter's literal tuning (paper-literal) cases")
    p.set_defaults(func=run)


def _fly(case: tuple, plant: str, traj_data: dict, aircraft: str = "J3Cub") -> dict[str, Any]:
    """Worker: fly one case; returns the result as a dict and the metrics."""
    from threadpoolctl import threadpool_limits

    from flatmpc.sim.runner import run_case
    from flatmpc.formats.scenario_file import load_scenario
    from flatmpc.planning.trajectory import Trajectory
    from flatmpc.settings.wind import Wind

    cid, title, scen, mode, wspeed, wfrom, path_start = case
    with threadpool_limits(limits=1, user_api="blas"):
        sc = load_scenario(scen)
        sim = dataclasses.replace(sc.simulation, plant=plant, aircraft=aircraft,
                                  wind=Wind.from_meteo(wspeed, math.radians(wfrom)))
        sc = sc.with_(simulation=sim)
        traj = Trajectory.from_dict(traj_data)
        start = sc.simulation.path_start if path_start else None
        res, met = run_case(sc, traj, mode, start)
    return {"result": res.to_dict(), "metrics": met.to_dict()}


def run(args: argparse.Namespace) -> int:
    from flatmpc.formats.results import (atomic_write_text, provenance, save_result,
                                         save_trajectory, write_flight_csv, write_json)
    from flatmpc.control.modes import MODES
    from flatmpc.planning.planner import plan
    from flatmpc.plots.flight import plot_errors_inputs, plot_flight_3d, plot_flights_3d
    from flatmpc.plots.trajectory import plot_reference_inputs, plot_reference_path
    from flatmpc.formats.scenario_file import load_scenario
    from flatmpc.sim.loop import SimResult
    from flatmpc.commands.trajectory import plan_summary

    from flatmpc.settings.scenario import PLANTS

    plants = [p.strip() for p in args.plants.split(",") if p.strip()]
    for p in plants:
        if p not in PLANTS:
            raise ScenarioError(f"--plants: expected a comma list of {', '.join(PLANTS)}; got "
                                f"{args.plants!r}")
    if args.workers is not None and args.workers < 1:
        raise ScenarioError(f"--workers: expected an integer >= 1, got {args.workers}")
    t_start = time.perf_counter()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sc = load_scenario("paper")
    p = plan(sc.mission, sc.limits, sc.planner)
    traj = p.trajectory
    save_trajectory(out / "trajectory.npz", traj)
    plot_reference_path(traj, out / "fig8_6_reference_path.png", "Reference trajectory (paper)")
    plot_reference_inputs(traj, sc.limits, out / "fig8_7_reference_inputs.png")
    print(f"reference: {traj.length:.0f} m in {traj.duration:.1f} s, planned and verified in "
          f"{p.solve_s:.2f} s (max violation {p.report.max_violation:g})")

    cases = [c for c in CASES if not (args.no_literal and c[2] == "paper-literal")]
    skipped = [c for c in cases if c[3] not in MODES]
    cases = [c for c in cases if c[3] in MODES]
    jobs = [(c, plant) for plant in plants for c in cases]
    workers = args.workers or min(len(jobs), os.cpu_count() or 1)
    td = traj.to_dict()
    results: dict[str, dict[str, Any]] = {}
    with ProcessPoolExecutor(max_workers=workers) as ex:
        futs = {(c[0], plant): ex.submit(_fly, c, plant, td, args.aircraft) for c, plant in jobs}
        for (cid, plant), fut in futs.items():
            results[f"{cid}__{plant}"] = fut.result()
            m = results[f"{cid}__{plant}"]["metrics"]
            print(f"  {plant} {cid}: path error rms {m['path_error_rms_m']:.3g} m, "
                  f"max waypoint miss {m['max_waypoint_miss_m']:.3g} m, wall {m['wall_s']:.1f} s")

    summary: dict[str, Any] = {"reference": plan_summary(p), "cases": {}}
    lines = ["| case | plant | " + " | ".join(_COLUMNS) + " |",
             "|---" * (len(_COLUMNS) + 2) + "|"]
    for (c, plant) in jobs:
        key = f"{c[0]}__{plant}"
        res = SimResult.from_dict(results[key]["result"])
        met = results[key]["metrics"]
        summary["cases"][key] = {"title": c[1], "scenario": c[2], "mode": c[3], "plant": plant,
                                 "wind_speed": c[4], "wind_from_deg": c[5], **met}
        d = out / key
        d.mkdir(exist_ok=True)
        save_result(d / "result.npz", res)
        write_flight_csv(d / "flight.csv", res)
        write_json(d / "metrics.json", summary["cases"][key])
        title = f"{c[1]} ({plant})"
        plot_flight_3d(res, traj, d / "flight_3d.png", title)
        plot_errors_inputs(res, traj, sc.limits, d / "errors_inputs.png", title)
        cells = []
        for col in _COLUMNS:
            v = met[col]
            cells.append(("yes" if v else "no") if isinstance(v, bool) else
                         (f"{v:.3g}" if isinstance(v, float) else str(v)))
        lines.append(f"| {c[1]} | {plant} | " + " | ".join(cells) + " |")
    for plant in plants:   # Fig. 8.8 (a) and (b) side by side
        pair = [(f"{c[1]}", SimResult.from_dict(results[f"{c[0]}__{plant}"]["result"]))
                for c in cases if c[0].startswith("fig8_8")]
        if pair:
            plot_flights_3d(pair, traj, out / f"fig8_8_tracking_{plant}.png")
        key9 = f"fig8_9_path_wind__{plant}"
        if key9 in results:
            plot_flight_3d(SimResult.from_dict(results[key9]["result"]), traj,
                           out / f"fig8_9_path_following_{plant}.png",
                           f"Path following, 5 m/s from the east ({plant})")
    note = ""
    if skipped:
        note = ("\nNot run (mode not available in this version): "
                + ", ".join(f"{c[0]} ({c[3]})" for c in skipped) + "\n")
    command = (f"flatmpc paper --out {args.out} --plants {args.plants}"
               + (f" --aircraft {args.aircraft}" if "jsbsim" in plants else "")
               + (" --no-literal" if args.no_literal else ""))
    md = ("# flatmpc paper scenario (chapter Section 8.5)\n\n"
          f"Written by `{command}` ({provenance()}, {workers} worker processes).\n\n"
          f"Reference: {traj.length:.0f} m, {traj.duration:.1f} s, cruise {p.cruise_speed:.2f} m/s, "
          f"max limit violation {p.report.max_violation:g} (verified on {p.report.grid_points} points).\n\n"
          + "\n".join(lines) + "\n" + note
          + f"\nWall time of the whole command: {time.perf_counter() - t_start:.1f} s.\n")
    summary["wall_s"] = time.perf_counter() - t_start
    write_json(out / "metrics.json", summary)
    atomic_write_text(out / "summary.md", md)
    print(md)
    print(f"wrote {out}/summary.md, metrics.json and figures")
    return 0
