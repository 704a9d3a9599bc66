"""Off-nominal campaign: the MPC modes against L1 on the 6-DOF plant in wind and turbulence,
and on the 3-DOF plant from a ring of starts off the path with several headings.

Prints, per class of flights and mode, the completion rate, the median and p95 of
``path_error_rms_m`` and the worst waypoint miss, as a Markdown table.

    python benchmarks/bench_robust.py [--jobs 2] [--modes path,tracking,l1]
        [--directions 0,90,180,270] [--seeds 0] [--headings 0,90,180,270] [--out FILE.json]

The full grid of issue 13 (8 directions, 3 seeds) is ``--directions 0,45,90,135,180,225,270,315
--seeds 0,1,2 --headings 0,45,90,135,180,225,270,315``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np


def _fly(case: dict) -> dict:
    from threadpoolctl import threadpool_limits

    from flatmpc.planner import plan
    from flatmpc.runner import run_case
    from flatmpc.scenario import load_scenario
    from flatmpc.wind import Wind

    with threadpool_limits(1):
        sc = load_scenario("paper")
        sim = dataclasses.replace(sc.simulation, plant=case["plant"], gusts=case["gusts"],
                                  seed=case["seed"],
                                  wind=Wind.from_meteo(case["wind"], math.radians(case["from"])))
        sc = sc.with_(simulation=sim)
        traj = plan(sc.mission, sc.limits, sc.planner).trajectory
        start = heading = None
        if case.get("offset") is not None:
            t = np.array([20.0])
            z, zd = traj.flat(t)[0], traj.flat(t, 1)[0]
            n = np.array([-zd[1], zd[0]]) / math.hypot(*zd)      # left of the path
            start = np.array([*(z + case["offset"] * n), traj.altitude])
            heading = math.radians(case["heading"])
        t0 = time.perf_counter()
        _, m = run_case(sc, traj, case["mode"], start, heading)
    return {**case, **m.to_dict(), "wall": time.perf_counter() - t0}


def _table(rows: list[dict]) -> str:
    out = ["| class | mode | flights | completed | path rms median [m] | path rms p95 [m] "
           "| worst waypoint miss [m] | step p99 max [ms] |", "|---|---|---|---|---|---|---|---|"]
    classes: dict[str, list[dict]] = {}
    for r in rows:
        classes.setdefault(r["class"], []).append(r)
    for cl, rs in classes.items():
        for mode in dict.fromkeys(r["mode"] for r in rs):
            g = [r for r in rs if r["mode"] == mode]
            e = np.array([r["path_error_rms_m"] for r in g])
            out.append(f"| {cl} | {mode} | {len(g)} | {sum(r['completed'] for r in g)}/{len(g)} "
                       f"| {np.median(e):.3g} | {np.percentile(e, 95):.3g} "
                       f"| {max(r['max_waypoint_miss_m'] for r in g):.3g} "
                       f"| {max(r['solve_ms_p99'] for r in g):.2f} |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--modes", default="path,tracking,l1")
    ap.add_argument("--directions", default="0,90,180,270")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--headings", default="0,90,180,270")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    modes = a.modes.split(",")
    dirs = [float(v) for v in a.directions.split(",")]
    seeds = [int(v) for v in a.seeds.split(",")]
    cases = []
    for gusts in ("light", "moderate"):
        for speed in (0.0, 4.0, 8.0):
            for d in (dirs if speed else [0.0]):
                for seed in seeds:
                    for mode in modes:
                        cases.append({"class": f"6dof, {speed:g} m/s, {gusts}", "plant": "6dof",
                                      "gusts": gusts, "seed": seed, "wind": speed, "from": d,
                                      "mode": mode})
    for off in (50.0, 150.0, 300.0):
        for hd in (float(v) for v in a.headings.split(",")):
            for mode in modes:
                cases.append({"class": f"3dof, start {off:g} m off", "plant": "3dof",
                              "gusts": "none", "seed": 0, "wind": 0.0, "from": 0.0,
                              "mode": mode, "offset": off, "heading": hd})
    t0 = time.perf_counter()
    with ProcessPoolExecutor(a.jobs) as ex:
        rows = list(ex.map(_fly, cases))
    print(_table(rows))
    print(f"\n{len(rows)} flights on {a.jobs} workers in {time.perf_counter() - t0:.0f} s")
    if a.out:
        with open(a.out, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
