"""Planner robustness: how many flyable missions of each family plan, and how fast.

Families (all flyable by a fixed-wing at the chapter's limits; a failure is a false
"infeasible"):

* ``walk-120``: 8 waypoints, legs 400–700 m, turns up to ±120° (seeded);
* ``walk-170``: 8 waypoints, legs 600–1000 m, turns up to ±170° (seeded);
* ``s-turns``: 3 S-turns of 90–120° each way joined by links of 300–550 m;
* ``lawnmower``: surveys of 4–8 lanes 800–1200 m long, 200 m apart;
* ``figure-eight``: radius 250–400 m, 8 waypoints per circle;
* ``walk-128``: 128 waypoints, legs 400–700 m, turns up to ±90°.

Run: ``python benchmarks/bench_planner_families.py [--count N] [--markdown PAGE]``. Prints per family the
number planned, the infeasible ones with their messages, and the median/max planning time.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from flatmpc.errors import InfeasibleTrajectoryError
from flatmpc.planning.shapes import figure_eight, lawnmower, random_walk, s_turns
from flatmpc.planning.planner import plan
from flatmpc.formats.scenario_file import load_scenario


def families(count: int) -> dict[str, list]:
    rng = np.random.default_rng(7)
    return {
        "walk-120": [random_walk(8, s, (400, 700), 120) for s in range(count)],
        "walk-170": [random_walk(8, s, (600, 1000), 170) for s in range(count)],
        "s-turns": [s_turns(3, float(rng.uniform(90, 120)), float(rng.uniform(300, 550)))
                    for _ in range(max(1, count // 4))],
        "lawnmower": [lawnmower(int(rng.integers(4, 9)), float(rng.uniform(800, 1200)), 200.0)
                      for _ in range(max(1, count // 8))],
        "figure-eight": [figure_eight(float(rng.uniform(250, 400)))
                         for _ in range(max(1, count // 8))],
        "walk-128": [random_walk(128, s, (400, 700), 90) for s in range(max(1, count // 40))],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=260, help="missions per random-walk family")
    ap.add_argument("--only", default="", help="comma-separated family names")
    ap.add_argument("--markdown", metavar="PAGE", default=None,
                    help="also write the table as a results page (docs/results/planner-families.md)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    rows: list[str] = []
    refusals: list[str] = []
    sc = load_scenario("paper")
    only = set(filter(None, args.only.split(",")))
    print("family         planned  median_s  max_s")
    for name, missions in families(args.count).items():
        if only and name not in only:
            continue
        ok, times, fails = 0, [], []
        for i, m in enumerate(missions):
            t = time.perf_counter()
            try:
                plan(m, sc.limits, sc.planner)
                ok += 1
            except InfeasibleTrajectoryError as e:
                fails.append(f"  {name}[{i}]: {e}")
            times.append(time.perf_counter() - t)
        print(f"{name:13s} {ok:4d}/{len(missions):<4d} {statistics.median(times):8.3f} "
              f"{max(times):6.3f}", flush=True)
        rows.append(f"| {name} | {ok} / {len(missions)} | {statistics.median(times):.3f} "
                    f"| {max(times):.3f} |")
        for f in fails:
            print(f)
            refusals.append(f"- {f.strip()}")
    if args.markdown:
        from results_page import header, write      # this script's folder is on sys.path

        write(args.markdown, "\n".join([
            header("Planner families", "bench_planner_families.py", None,
                   time.perf_counter() - t0, ("numpy", "scipy", "osqp")),
            "Flyable mission families at the chapter's limits (the `paper` scenario's); a "
            "refusal is a false \"infeasible\". Families: " + "; ".join(
                line.strip("* ").rstrip(";.").replace("``", "`")
                for line in __doc__.splitlines() if line.startswith("* ")) + ".", "",
            "| family | planned | median [s] | max [s] |", "|---|---|---|---|", *rows, "",
            "Refusals: " + ("none." if not refusals else ""), *refusals]))


if __name__ == "__main__":
    main()
