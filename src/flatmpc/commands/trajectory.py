"""``flatmpc trajectory``: plan the reference of a scenario, verify it, write it out."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from flatmpc.errors import ScenarioError

__all__ = ["add_parser", "run", "plan_summary"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    from flatmpc.commands import add_profile_argument

    p = sub.add_parser("trajectory", help="plan and verify the flat reference trajectory",
                       description="Plan the flat B-spline reference of SCENARIO, verify every "
                                   "limit on a fine grid, and write it out.")
    p.add_argument("scenario", nargs="?", default="paper",
                   help="TOML file, mission file (.plan, .waypoints, .txt) or built-in name "
                        "(default: paper)")
    add_profile_argument(p)
    p.add_argument("--out", metavar="DIR",
                   help="write trajectory.npz, reference.geojson and the figures here")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--samples", metavar="FILE.csv", help="export the reference sampled at --rate")
    p.add_argument("--export-plan", metavar="FILE.plan",
                   help="write the reference as a QGroundControl plan of dense waypoints (every "
                        "50 m along the path, and at the mission's waypoints) for an autopilot "
                        "that cannot fly a spline")
    p.add_argument("--rate", type=float, default=10.0, metavar="HZ",
                   help="sampling rate of --samples [Hz] (default 10)")
    p.set_defaults(func=run)


def plan_summary(plan, origin=None) -> dict:  # noqa: ANN001 - a planner.Plan, a geo.Origin
    """The JSON summary of a :class:`~flatmpc.planning.planner.Plan` (keys documented in the docs' Command-line outputs page):
    ``origin`` is ``{lat, lon, alt}`` (``None`` when unknown), ``waypoints`` the mission's
    waypoints in the local frame as ``[north, east, altitude]`` (the start not included)."""
    r, tr = plan.report, plan.trajectory
    return {
        "duration_s": tr.duration,
        "length_m": tr.length,
        "waypoint_error_max_m": r.waypoint_error_max_m,
        "airspeed_min": r.airspeed_min,
        "airspeed_max": r.airspeed_max,
        "bank_max_abs": r.bank_max_abs,
        "airspeed_rate_max_abs": r.airspeed_rate_max_abs,
        "bank_rate_max_abs": r.bank_rate_max_abs,
        "altitude_min": r.altitude_min,
        "altitude_max": r.altitude_max,
        "climb_rate_max_abs": r.climb_rate_max_abs,
        "vertical_accel_max_abs": r.vertical_accel_max_abs,
        "max_violation": r.max_violation,
        "cruise_speed": plan.cruise_speed,
        "verification_points": r.grid_points,
        "solve_s": plan.solve_s,
        "origin": origin.as_dict() if origin is not None else None,
        "waypoints": np.asarray(tr.waypoints, float)[1:, :3].tolist(),
        "detours": [d.as_dict() for d in plan.detours],
    }


def samples_csv(traj, rate: float) -> str:  # noqa: ANN001 - a Trajectory
    """The reference sampled at ``rate`` Hz as CSV text ``t,x,y,psi,v_a,phi,h`` (SI; ``h``
    the altitude)."""
    if not math.isfinite(rate) or rate <= 0:
        raise ScenarioError(f"--rate: expected a sampling rate > 0 Hz, got {rate}")
    n = int(math.floor(traj.duration * rate + 1e-9)) + 1
    t = traj.t0 + np.arange(n) / rate
    x, u = traj.state_input(t)
    data = np.column_stack([t, x, u, traj.altitude_at(t)])
    lines = ["t,x,y,psi,v_a,phi,h"] + [",".join(f"{v:.9g}" for v in row) for row in data]
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    from flatmpc.formats.results import atomic_write_text, save_trajectory
    from flatmpc.planning.planner import plan
    from flatmpc.formats.scenario_file import load_scenario
    from flatmpc.commands import print_warnings

    sc = load_scenario(args.scenario, args.profile)
    print_warnings("trajectory", sc)
    if args.samples is not None and (not math.isfinite(args.rate) or args.rate <= 0):
        raise ScenarioError(f"--rate: expected a sampling rate > 0 Hz, got {args.rate}")
    p = plan(sc.mission, sc.limits, sc.planner)
    traj = p.trajectory.with_origin(sc.origin)
    summary = plan_summary(p, sc.origin)
    if args.out:
        from flatmpc.formats.geodata import write_reference_geojson
        from flatmpc.plots.trajectory import (plot_reference_altitude, plot_reference_inputs,
                                        plot_reference_path)

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        save_trajectory(out / "trajectory.npz", traj)
        write_reference_geojson(out / "reference.geojson", traj, {"scenario": sc.name})
        plot_reference_path(p.trajectory, out / "fig8_6_reference_path.png",
                            f"Reference trajectory ({sc.name})")
        plot_reference_inputs(p.trajectory, sc.limits, out / "fig8_7_reference_inputs.png")
        if not p.trajectory.is_level:
            plot_reference_altitude(p.trajectory, sc.limits, out / "reference_altitude.png")
        atomic_write_text(out / "trajectory_summary.json", json.dumps(summary, indent=2) + "\n")
    if args.samples:
        atomic_write_text(Path(args.samples), samples_csv(p.trajectory, args.rate))
    if args.export_plan:
        from flatmpc.formats.geodata import origin_of
        from flatmpc.formats.missions import plan_from_trajectory, write_plan

        origin, src = origin_of(traj)
        if src == "default":
            print("flatmpc trajectory: warning: the scenario has no origin: the plan is placed at "
                  f"the default origin {origin.lat_deg}, {origin.lon_deg}, {origin.alt_m:g} m "
                  "(give [mission] origin = [lat, lon, alt])", file=sys.stderr)
        write_plan(Path(args.export_plan), plan_from_trajectory(traj, origin))
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{sc.name}: {summary['length_m']:.1f} m in {summary['duration_s']:.1f} s "
              f"(cruise {summary['cruise_speed']:.2f} m/s), max waypoint error "
              f"{summary['waypoint_error_max_m']:.2e} m, max violation {summary['max_violation']:.3g}, "
              f"planned in {summary['solve_s']:.2f} s")
        if args.out:
            print(f"wrote {args.out}/trajectory.npz, reference.geojson and figures")
    return 0
