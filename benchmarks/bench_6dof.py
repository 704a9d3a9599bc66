"""6-DOF closed loop: wall time of the paper scenario (tracking, no wind and 5 m/s from the
east, light gusts), target <= 30 s. Run: ``python benchmarks/bench_6dof.py``."""

from __future__ import annotations

import dataclasses
import math
import time

from threadpoolctl import threadpool_limits

from flatmpc.planning.planner import plan
from flatmpc.sim.runner import run_case
from flatmpc.formats.scenario_file import load_scenario
from flatmpc.settings.wind import Wind


def main() -> None:
    sc = load_scenario("paper")
    with threadpool_limits(limits=1, user_api="blas"):
        traj = plan(sc.mission, sc.limits, sc.planner).trajectory
        for label, wind, gusts in (("no wind", Wind(), "none"),
                                   ("5 m/s from east", Wind.from_meteo(5, math.pi / 2), "none"),
                                   ("5 m/s from east, light gusts", Wind.from_meteo(5, math.pi / 2), "light")):
            s = sc.with_(simulation=dataclasses.replace(sc.simulation, plant="6dof", wind=wind, gusts=gusts))
            t = time.perf_counter()
            res, met = run_case(s, traj, "tracking")
            print(f"6dof tracking, {label}: {met.steps} steps in {time.perf_counter() - t:.1f} s wall "
                  f"(loop {met.wall_s:.1f} s), path error rms {met.path_error_rms_m:.2f} m, "
                  f"completed={met.completed}")


if __name__ == "__main__":
    main()
