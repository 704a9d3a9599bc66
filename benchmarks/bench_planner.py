"""Planner benchmark: the paper trajectory (median of 5) and growth with waypoint count.

Run: ``python benchmarks/bench_planner.py``. Prints medians; no assertion.
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np
from threadpoolctl import threadpool_limits

from flatmpc.errors import InfeasibleTrajectoryError
from flatmpc.planning.planner import plan
from flatmpc.settings.scenario import Mission
from flatmpc.formats.scenario_file import load_scenario


def random_mission(n: int, seed: int = 0) -> Mission:
    """A seeded random walk of ``n`` waypoints 400–700 m apart, turning up to ±90°."""
    rng = np.random.default_rng(seed)
    psi = 0.0
    pts = [np.zeros(2)]
    for i in range(n):
        if i:
            psi += rng.uniform(-1.57, 1.57)
        pts.append(pts[-1] + rng.uniform(400, 700) * np.array([math.cos(psi), math.sin(psi)]))
    return Mission(np.array([0.0, 0.0, 150.0]), np.array(pts[1:]))


def median_time(fn, repeat: int = 5) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def main() -> None:
    sc = load_scenario("paper")
    with threadpool_limits(limits=1, user_api="blas"):
        med, p = median_time(lambda: plan(sc.mission, sc.limits, sc.planner))
        print(f"paper trajectory (8 waypoints): plan + verify median of 5 = {med:.3f} s "
              f"({p.qp_solves} KKT solves, {p.trajectory.duration:.1f} s flight, ok={p.report.ok})")
        print("waypoints  median_s  flight_s  ok")
        for n in (8, 16, 32, 64, 128):
            m = random_mission(n, seed=n)
            try:
                med, p = median_time(lambda: plan(m, sc.limits, sc.planner), repeat=3)
            except InfeasibleTrajectoryError as e:
                print(f"{n:9d}  infeasible: {e}")
                continue
            print(f"{n:9d}  {med:8.3f}  {p.trajectory.duration:8.1f}  {p.report.ok}")


if __name__ == "__main__":
    main()
