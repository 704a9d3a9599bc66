"""The QP solvers side by side: OSQP on the sparse QP against DAQP on the condensed one.

Run: ``python benchmarks/bench_qp.py [--quick]``. Flies the paper reference in the
``tracking``, ``path``, ``speed`` and ``speed-linear`` modes with ``controller.qp_solver = "osqp"``
and ``"daqp"``: on the 3-DOF plant under 5 m/s from the east, and on the 6-DOF plant
under 8 m/s from 45° in moderate turbulence (seed 3). Prints per flight the median and
p99 of the step's optimisation time (``SimResult.solve_s``, the QP with its set-up of the
step), the steps at OSQP's iteration limit, the solver failures, and the path error;
then the ratio of the p99s. Times are CPU-bound wall times of this machine: compare
within one run.
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import numpy as np
from threadpoolctl import threadpool_limits

import flatmpc as fm

CASES = (("3dof", 5.0, 90.0, "none"), ("6dof", 8.0, 45.0, "moderate"))
MODES = ("tracking", "path", "speed", "speed-linear")
SOLVERS = ("osqp", "daqp")


def fly(sc: fm.Scenario, traj: fm.Trajectory, mode: str, solver: str, plant: str, speed: float,
        from_deg: float, gusts: str) -> dict[str, float]:
    s = sc.with_(controller=dataclasses.replace(sc.controller, qp_solver=solver),
                 simulation=dataclasses.replace(
                     sc.simulation, plant=plant, gusts=gusts, seed=3,
                     wind=fm.Wind.from_meteo(speed, math.radians(from_deg))))
    res, m = fm.run_case(s, traj, mode)
    ms = 1e3 * res.solve_s
    return {"median": float(np.median(ms)), "p99": float(np.percentile(ms, 99)),
            "max_iter": int(np.count_nonzero(res.status == fm.SolverStatus.MAX_ITER)),
            "failures": int(m.solver_failures), "rms": m.path_error_rms_m,
            "completed": m.completed}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the path mode only")
    args = ap.parse_args()
    sc = fm.load_scenario("paper")
    traj = fm.plan_scenario(sc)
    modes = ("path",) if args.quick else MODES
    print(f"{'plant':5} {'wind':12} {'gusts':9} {'mode':13} {'solver':6} {'median ms':>9} "
          f"{'p99 ms':>8} {'max-iter':>8} {'fail':>4} {'rms m':>8}")
    with threadpool_limits(limits=1, user_api="blas"):
        for plant, speed, from_deg, gusts in CASES:
            for mode in modes:
                p99 = {}
                for solver in SOLVERS:
                    r = fly(sc, traj, mode, solver, plant, speed, from_deg, gusts)
                    p99[solver] = r["p99"]
                    print(f"{plant:5} {f'{speed:g}@{from_deg:g}':12} {gusts:9} {mode:13} "
                          f"{solver:6} {r['median']:9.3f} {r['p99']:8.3f} {r['max_iter']:8d} "
                          f"{r['failures']:4d} {r['rms']:8.4f}"
                          + ("" if r["completed"] else "  (not completed)"))
                print(f"{'':49} p99 daqp / osqp = {p99['daqp'] / p99['osqp']:.2f}")


if __name__ == "__main__":
    main()
