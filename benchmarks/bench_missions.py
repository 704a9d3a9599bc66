"""Plan and fly every mission file of a folder: how many load, plan (with and without
detours) and fly through every waypoint.

    python benchmarks/bench_missions.py DIR [--profile arduplane] [--no-fly] [--jobs 2]

DIR holds mission files (``.waypoints``, ``.txt``, ``.plan``), e.g. the test missions of
ArduPilot's ``Tools/autotest``, PX4's ``test/mavsdk_tests`` and QGroundControl's
``test/plans`` (the project ships none: gather your own). Each file is loaded with the
profile's limits, planned with detours and without, and the plan with detours is flown on
the 3-DOF plant in ``path`` mode. Prints one line per file and the counts; a file the
loader or the planner refuses is listed with the reason.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

SUFFIXES = (".waypoints", ".txt", ".plan")


def one(path: str, profile: str, fly: bool) -> dict:
    """Load, plan (with and without detours) and fly one file; a dict of what happened."""
    warnings.simplefilter("ignore")
    import flatmpc as fm
    from flatmpc.sim.runner import run_case

    out: dict = {"file": Path(path).name}
    try:
        sc = fm.load_scenario(path, profile)
    except fm.ScenarioError as e:
        return {**out, "status": "not loaded", "reason": str(e)}
    out["waypoints"] = len(sc.mission.waypoints)
    try:
        fm.plan(sc.mission, sc.limits, dataclasses.replace(sc.planner, detours=False))
        out["plans_without_detours"] = True
    except fm.InfeasibleTrajectoryError:
        out["plans_without_detours"] = False
    t = time.perf_counter()
    try:
        p = fm.plan(sc.mission, sc.limits, sc.planner)
    except fm.InfeasibleTrajectoryError as e:
        return {**out, "status": "refused", "plan_s": time.perf_counter() - t, "reason": str(e)}
    out.update(status="planned", plan_s=time.perf_counter() - t, detours=len(p.detours))
    if fly:
        sc3 = sc.with_(simulation=dataclasses.replace(sc.simulation, plant="3dof"))
        _, met = run_case(sc3, p.trajectory, "path")
        out.update(completed=met.completed, max_waypoint_miss_m=met.max_waypoint_miss_m)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folder", type=Path)
    ap.add_argument("--profile", default="arduplane")
    ap.add_argument("--no-fly", action="store_true", help="plan only")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", type=Path, help="write the per-file results here")
    args = ap.parse_args(argv)
    files = sorted(str(f) for f in args.folder.iterdir() if f.suffix.lower() in SUFFIXES)
    if not files:
        print(f"no mission files in {args.folder}", file=sys.stderr)
        return 2
    with ProcessPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(one, files, [args.profile] * len(files),
                             [not args.no_fly] * len(files)))
    for r in rows:
        extra = (f"{r['detours']} detour(s), {r['plan_s']:.1f} s"
                 + (f", miss {r['max_waypoint_miss_m']:.3f} m" if "completed" in r else "")
                 if r["status"] == "planned" else " ".join(r["reason"].split())[:160])
        print(f"{r['status']:>10}  {r['file'][:60]:60}  {extra}")
    loaded = [r for r in rows if r["status"] != "not loaded"]
    planned = [r for r in loaded if r["status"] == "planned"]
    flown = [r for r in planned if r.get("completed") and r["max_waypoint_miss_m"] < 2.0]
    print(f"\n{len(rows)} files, {len(loaded)} load; {len(planned)} plan with detours "
          f"({sum(1 for r in planned if r['detours'])} use one), "
          f"{sum(1 for r in loaded if r['plans_without_detours'])} without; "
          + ("" if args.no_fly else f"{len(flown)} fly through every waypoint within 2 m; ")
          + f"profile {args.profile}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
