"""``flatmpc simulate``: plan a scenario's reference, fly it in closed loop, report metrics.

A scenario that replans (``[[events]]`` or a ``[moving_target]``) adds ``replans`` to the
summary (one entry per attempt, :func:`~flatmpc.sim.runner.replan_attempts`; the key is
absent for a scenario that does not replan), and every rejected replan is a warning line
on stderr: the vehicle kept its reference, which the metrics alone do not show.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flatmpc.errors import ScenarioError
from flatmpc.sim.runner import make_plant, replan_attempts, run_case  # noqa: F401  (re-exported for callers)

__all__ = ["add_parser", "make_plant", "parse_start", "rejection_warnings", "run", "run_case"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    from flatmpc.commands import add_plant_arguments, add_profile_argument

    from flatmpc.control.modes import MODE_NAMES

    p = sub.add_parser("simulate", help="fly the reference in closed loop and report metrics",
                       description="Plan the reference of SCENARIO, fly it in closed loop with the "
                                   "chosen controller and plant, and print the metrics.")
    p.add_argument("scenario", nargs="?", default="paper",
                   help="TOML file, mission file (.plan, .waypoints, .txt) or built-in name "
                        "(default: paper)")
    add_profile_argument(p)
    p.add_argument("--mode", default=None, choices=MODE_NAMES,
                   help="controller (default: tracking, or the mode of --controller)")
    add_plant_arguments(p)
    p.add_argument("--wind", metavar="DX,DY|SPEED@FROM_DEG", default=None,
                   help="steady wind: components 'dx,dy' [m/s north,east] or a speed and the "
                        "direction it blows from, e.g. '5@90' (5 m/s from the east)")
    p.add_argument("--start", metavar="X,Y,Z[,HEADING_DEG]", default=None,
                   help="start of the vehicle [m north,east,altitude] and optionally its heading "
                        "[deg from north toward east] (default: on the reference, with the heading "
                        "and airspeed of the wind-aware flat maps, i.e. crabbed into the wind; an "
                        "off-reference start without a heading flies the path's direction at its "
                        "closest point)")
    p.add_argument("--gusts", choices=("none", "light", "moderate"), default=None,
                   help="turbulence preset: the 6-DOF plant's Dryden gusts or JSBSim's "
                        "MIL-F-8785C turbulence (default: the scenario's, none)")
    p.add_argument("--seed", type=int, default=None, help="seed of the turbulence (default: the scenario's, 0)")
    p.add_argument("--noise", metavar="SX,SY,SPSI,SH,SVA,SPHI", default=None,
                   help="measurement noise standard deviations (m, rad, m/s)")
    p.add_argument("--delay-steps", type=int, default=None, help="measurement delay [controller steps]")
    p.add_argument("--nan-rate", type=float, default=None,
                   help="probability per step of a NaN measurement entry (rejected by the guard)")
    p.add_argument("--outlier-rate", type=float, default=None,
                   help="probability per step of an out-of-range measurement (rejected by the guard)")
    p.add_argument("--out", metavar="DIR",
                   help="write result.npz, flight.csv, metrics.json, the geodata "
                        "(reference.geojson, flight.geojson, flight.kml) and figures")
    p.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    p.add_argument("--controller", metavar="DIR", default=None,
                   help="fly the compiled C controller of a project written by `flatmpc codegen` "
                        "(and built) instead of the Python one; it must have been generated for "
                        "this scenario's reference and mode")
    p.set_defaults(func=run)


def parse_start(text: str) -> tuple[np.ndarray, float | None]:
    """``"X,Y,Z[,HEADING_DEG]"`` (or ``"X,Y"``) → ``(position, heading [rad] or None)``.

    Raises :class:`ScenarioError` naming ``--start`` for anything else.
    """
    try:
        v = np.array([float(s) for s in text.split(",")])
    except ValueError:
        v = np.zeros(0)
    if v.shape not in ((2,), (3,), (4,)) or not np.all(np.isfinite(v)):
        raise ScenarioError(f"--start: expected 'X,Y,Z[,HEADING_DEG]' (m north,east,altitude; "
                            f"heading in degrees from north toward east), got {text!r}")
    if v.size == 4:
        return v[:3], math.radians(float(v[3]))
    return v, None


def parse_noise(text: str) -> tuple[float, ...]:
    """``"SX,SY,SPSI,SH,SVA,SPHI"`` → the standard deviations as floats (their count and
    signs are checked by :class:`~flatmpc.settings.scenario.SimulationSettings`).

    Raises :class:`ScenarioError` naming ``--noise`` for a value that is not a number.
    """
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ScenarioError(f"--noise: expected 6 comma-separated numbers, got {text!r}") from None


def rejection_warnings(attempts: Sequence[dict[str, Any]]) -> list[str]:
    """One line per rejected replan of ``attempts`` (:func:`~flatmpc.sim.runner.replan_attempts`):
    ``warning: replan at t=35.0 s rejected: <reason>; kept the current reference``."""
    return [f"warning: replan at t={a['t']:.1f} s rejected: {' '.join(a['reason'].split())}; "
            f"kept the current reference" for a in attempts if not a["ok"]]


def _override(sc: Any, args: argparse.Namespace) -> Any:
    from flatmpc.commands import plant_settings

    from flatmpc.settings.wind import parse_wind

    sim = sc.simulation
    if args.wind is not None:
        w = parse_wind(args.wind)
        if w.speed >= sc.limits.airspeed_min:
            raise ScenarioError(f"--wind: speed {w.speed:.2f} m/s must be below the minimum airspeed "
                                f"{sc.limits.airspeed_min} m/s, or the vehicle cannot make headway")
        sim = dataclasses.replace(sim, wind=w)
    sim = plant_settings(sim, args)
    if args.gusts is not None:
        sim = dataclasses.replace(sim, gusts=args.gusts)
    faults: dict[str, Any] = {}
    if args.noise is not None:
        faults["noise_std"] = parse_noise(args.noise)
    for name in ("delay_steps", "nan_rate", "outlier_rate"):
        if getattr(args, name) is not None:
            faults[name] = getattr(args, name)
    if faults:
        try:
            sim = dataclasses.replace(sim, **faults)
        except ScenarioError as e:
            raise ScenarioError(str(e).replace("simulation.", "--").replace("_", "-")) from None
    if args.seed is not None:
        if args.seed < 0:
            raise ScenarioError(f"--seed: expected an integer >= 0, got {args.seed}")
        sim = dataclasses.replace(sim, seed=args.seed)
    return sc.with_(simulation=sim)


def run(args: argparse.Namespace) -> int:
    from flatmpc.control.modes import MODES
    from flatmpc.planning.planner import plan
    from flatmpc.formats.scenario_file import load_scenario

    from flatmpc.commands import print_warnings

    sc = _override(load_scenario(args.scenario, args.profile), args)
    print_warnings("simulate", sc)
    factory: Any = None
    if args.controller is not None:
        from flatmpc.codegen import CompiledController

        probe = CompiledController.manifest_of(args.controller)
        if args.mode is not None and args.mode != probe["mode"]:
            raise ScenarioError(f"--mode: {args.controller!r} is a compiled {probe['mode']!r} "
                                f"controller, got --mode {args.mode}")
        args.mode = probe["mode"]
        ctrl_dir = args.controller
        factory = lambda scenario, trajectory: CompiledController(ctrl_dir, trajectory)  # noqa: E731
    args.mode = args.mode or "tracking"
    if args.mode not in MODES:
        from flatmpc.control.modes import make_controller

        make_controller(args.mode, sc, None)  # type: ignore[arg-type]  # raises "not available yet"
    start, heading = parse_start(args.start) if args.start is not None else (None, None)
    planned = plan(sc.mission, sc.limits, sc.planner)
    traj = planned.trajectory.with_origin(sc.origin)
    if args.controller is not None:
        from flatmpc.codegen.compiled import manifest_mismatches

        for line in manifest_mismatches(probe, sc, traj, args.controller):
            print(f"flatmpc simulate: warning: {line}", file=sys.stderr)
    res, met = run_case(sc, traj, args.mode, start, heading, controller_factory=factory)
    summary = {"scenario": sc.name, "mode": args.mode, "plant": sc.simulation.plant,
               "wind": sc.simulation.wind.label(), **met.to_dict()}
    if args.controller is not None:
        summary["controller"] = {"compiled": str(args.controller)}
    if sc.origin is not None:
        summary["origin"] = sc.origin.as_dict()
    if "autopilot" in res.meta:      # what the JSBSim plant's autopilot design found
        summary["aircraft"] = sc.simulation.aircraft
        summary["autopilot"] = res.meta["autopilot"].splitlines()
        for line in summary["autopilot"]:
            print(f"flatmpc simulate: {line}", file=sys.stderr)
    if planned.detours:
        summary["detours"] = [d.as_dict() for d in planned.detours]
    attempts = replan_attempts(res.meta)
    if attempts is not None:
        summary["replans"] = attempts
        for line in rejection_warnings(attempts):
            print(f"flatmpc simulate: {line}", file=sys.stderr)
    if args.mode == "tracking":
        from flatmpc.control.mpc.linearization import LinearizationTable

        # the linearization-error bound (8.17) per Voronoi cell of the nominal table, by sampling
        c = sc.controller
        table = LinearizationTable(traj, c.n_lin, c.dt_pred, c.discretization)
        eb = table.error_bounds()
        ok = np.isfinite(eb.max_norm)
        summary["linearization"] = {**table.summary(),
                                    "error_bound_max": float(np.max(eb.max_norm[ok])),
                                    "error_bound_median": float(np.median(eb.max_norm[ok]))}
    if args.out:
        from flatmpc.formats.geodata import write_flight_geodata
        from flatmpc.formats.results import save_result, save_trajectory, write_flight_csv, write_json
        from flatmpc.plots.flight import plot_altitude, plot_errors_inputs, plot_flight_3d

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        save_result(out / "result.npz", res)
        save_trajectory(out / "trajectory.npz", traj)
        write_flight_csv(out / "flight.csv", res)
        write_json(out / "metrics.json", summary)
        title = f"{sc.name}, {args.mode}, {sc.simulation.plant}, {sc.simulation.wind.label()}"
        write_flight_geodata(out, res, traj, met.to_dict(),
                             {k: summary[k] for k in ("scenario", "mode", "plant", "wind")}, title)
        plot_flight_3d(res, traj, out / "flight_3d.png", title)
        plot_errors_inputs(res, traj, sc.limits, out / "errors_inputs.png", title)
        if "h_ref" in res.extras:
            plot_altitude(res, out / "altitude.png", title)
        if traj.origin is not None:
            from flatmpc.plots.geo import plot_flight_map

            plot_flight_map(res, traj, out / "map.png", title,
                            note=f"max waypoint miss {met.max_waypoint_miss_m:.3g} m\n"
                                 f"path error rms {met.path_error_rms_m:.3g} m, "
                                 f"max {met.path_error_max_m:.3g} m")
        if args.mode in ("path", "speed", "speed-linear"):
            from flatmpc.plots.pathfollow import plot_retiming

            plot_retiming(res, out / "retiming.png", title)
        if "replan" in res.meta:
            from flatmpc.plots.replan import plot_replanned_flight
            from flatmpc.sim.runner import references_from_meta

            plot_replanned_flight(res, references_from_meta(res.meta), out / "replanning.png", title)
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{sc.name} [{args.mode}{' (C)' if args.controller else ''}, {sc.simulation.plant}, {sc.simulation.wind.label()}]: "
              f"{'completed' if met.completed else 'NOT completed (' + met.end + ')'} in "
              f"{met.flight_time_s:.1f} s; path error rms {met.path_error_rms_m:.3g} m "
              f"(max {met.path_error_max_m:.3g}), tracking rms {met.tracking_error_rms_m:.3g} m, "
              f"max waypoint miss {met.max_waypoint_miss_m:.3g} m"
              f"{f' ({met.waypoints_skipped} waypoints skipped)' if met.waypoints_skipped else ''}"
              f"; solve median "
              f"{met.solve_ms_median:.3f} ms, p99 {met.solve_ms_p99:.3f} ms, "
              f"{met.solver_failures} failures"
              f"{'' if attempts is None else _replan_counts(attempts)}"
              f"; wall {met.wall_s:.1f} s")
        if args.out:
            print(f"wrote {args.out}/result.npz, flight.csv, metrics.json, reference.geojson, "
                  f"flight.geojson, flight.kml and figures")
    return 0


def _replan_counts(attempts: Sequence[dict[str, Any]]) -> str:
    n_ok = sum(1 for a in attempts if a["ok"])
    return f"; replans {n_ok} ok, {len(attempts) - n_ok} rejected"
