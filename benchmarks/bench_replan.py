"""Replanning benchmark: time to replan from a point of the paper reference with 2, 5
and 10 remaining waypoints (median of 5). Run: ``python benchmarks/bench_replan.py``."""

from __future__ import annotations

import statistics
import time

import numpy as np
from threadpoolctl import threadpool_limits

from flatmpc.errors import InfeasibleTrajectoryError
from flatmpc.planning.planner import plan
from flatmpc.control.replan import replan_from
from flatmpc.formats.scenario_file import load_scenario


def main() -> None:
    sc = load_scenario("paper")
    with threadpool_limits(limits=1, user_api="blas"):
        traj = plan(sc.mission, sc.limits, sc.planner).trajectory
        tau = 28.8     # in the first turn
        # the rest of the paper mission, then either a wide loop or a second lap (whose first
        # turn, 115° within 224 m at the bank-rate limit, the planner does not solve)
        lap = sc.mission.waypoints
        loop = np.array([[800.0, -300.0, 150.0], [900.0, 300.0, 150.0], [500.0, 700.0, 150.0]])
        cases = [("rest of mission", 2, np.vstack([lap[1:], loop])),
                 ("rest of mission", 5, np.vstack([lap[1:], loop])),
                 ("rest + wide loop", 10, np.vstack([lap[1:], loop])),
                 ("rest + second lap", 10, np.vstack([lap[1:], lap[:3]]))]
        print("case               remaining  median_s  ok")
        for label, n, pool in cases:
            wps = pool[:n]
            times = []
            try:
                for _ in range(5):
                    t = time.perf_counter()
                    p = replan_from(traj, tau, wps, sc)
                    times.append(time.perf_counter() - t)
            except InfeasibleTrajectoryError as e:
                print(f"{label:18s} {n:9d}  infeasible: {e}")
                continue
            print(f"{label:18s} {n:9d}  {statistics.median(times):8.3f}  {p.report.ok}")


if __name__ == "__main__":
    main()
