"""Replanning benchmark: time to replan from a point of the paper reference with 2, 5
and 10 remaining waypoints (median of 5). Run: ``python benchmarks/bench_replan.py``."""

from __future__ import annotations

import statistics
import time

import numpy as np
from threadpoolctl import threadpool_limits

from flatmpc.errors import InfeasibleTrajectoryError
from flatmpc.planner import plan
from flatmpc.replan import replan_from
from flatmpc.scenario import load_scenario


def main() -> None:
    sc = load_scenario("paper")
    with threadpool_limits(limits=1, user_api="blas"):
        traj = plan(sc.mission, sc.limits, sc.planner).trajectory
        tau = 28.8     # in the first turn
        # the rest of the paper mission, then a second lap
        lap = sc.mission.waypoints
        pool = np.vstack([lap[1:], lap[:3]])
        print("remaining  median_s  ok")
        for n in (2, 5, 10):
            wps = pool[:n]
            times = []
            try:
                for _ in range(5):
                    t = time.perf_counter()
                    p = replan_from(traj, tau, wps, sc)
                    times.append(time.perf_counter() - t)
            except InfeasibleTrajectoryError as e:
                print(f"{n:9d}  infeasible: {e}")
                continue
            print(f"{n:9d}  {statistics.median(times):8.3f}  {p.report.ok}")


if __name__ == "__main__":
    main()
