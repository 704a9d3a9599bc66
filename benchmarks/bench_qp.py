"""The QP solvers side by side: OSQP on the sparse QP against DAQP on the condensed one.

Run: ``python benchmarks/bench_qp.py [--quick] [--exact-every K]``. Flies the paper
reference in the ``tracking``, ``path``, ``speed`` and ``speed-linear`` modes with
``controller.qp_solver = "osqp"`` and ``"daqp"``: on the 3-DOF plant under 5 m/s from
the east, and on the 6-DOF plant under 8 m/s from 45° in moderate turbulence (seed 3).

Prints per flight:

- ``step``: the median and p99 of the step's optimisation time (``SimResult.solve_s``:
  the QP with its set-up of the step, the references and the model of the horizon);
- ``QP``: the median and p99 of the time inside the QP backend alone (pushing the step's
  data to the solver, re-condensing where the model changed, and the solve), every QP of
  the flight (the ``speed`` mode solves several per step);
- the steps at OSQP's iteration limit, the solver failures, the path error;
- with ``--exact-every K``, for every K-th QP of the flight (its data kept in flight,
  checked after it, outside the times): the largest relative gap of its objective to a
  reference solve of the same QP, ``|J − J*| / max(|J*|, 1)`` (``J = ½ zᵀPz + qᵀz`` of the
  full, uncondensed QP; ``J*`` from DAQP cold-started on that full QP, its dynamics as
  equality rows, at primal tolerance 1e-12: another formulation than the condensed one
  the controller solves), and the largest constraint violation of its solution.

then the ratios daqp / osqp of the p99s. Times are CPU-bound wall times of this machine:
compare within one run.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np
import daqp
import scipy.sparse as sp
from threadpoolctl import threadpool_limits

import flatmpc as fm
from flatmpc.control.mpc.qp import LinearMPC

CASES = (("3dof", 5.0, 90.0, "none"), ("6dof", 8.0, 45.0, "moderate"))
MODES = ("tracking", "path", "speed", "speed-linear")
SOLVERS = ("osqp", "daqp")


class _Probe:
    """Times the QP backend of every :class:`LinearMPC` made while it is installed and,
    every ``every``-th QP, compares its solution with a high-accuracy solve."""

    def __init__(self, every: int) -> None:
        self.every = every
        self.times: list[float] = []
        self.gaps: list[float] = []
        self.violations: list[float] = []
        self.kept: list[tuple] = []
        self.reference_failures = 0
        self._count = 0
        self._orig = (LinearMPC._setup_solver, LinearMPC._solver_update, LinearMPC._solver_solve)

    def __enter__(self) -> "_Probe":
        setup, update, solve = self._orig
        probe = self

        def _setup_solver(mpc, Pcsc, q, Acsc):
            mpc._probe_P = Pcsc.copy()                 # the structures, for the reference solve
            mpc._probe_A = Acsc.copy()
            setup(mpc, Pcsc, q, Acsc)

        def _solver_update(mpc, q, Px, Ax):
            t0 = time.perf_counter()
            update(mpc, q, Px, Ax)
            mpc._probe_t = time.perf_counter() - t0

        def _solver_solve(mpc):
            t0 = time.perf_counter()
            out = solve(mpc)
            probe.times.append(mpc._probe_t + time.perf_counter() - t0)
            probe._count += 1
            if probe.every and probe._count % probe.every == 0 and out[1] is not None:
                probe.kept.append((mpc, mpc._Px.copy(), mpc._Ax.copy(), mpc._q.copy(),
                                   mpc._l.copy(), mpc._u.copy(),
                                   np.array(out[1][: mpc.n_var], float)))
            return out

        LinearMPC._setup_solver = _setup_solver
        LinearMPC._solver_update = _solver_update
        LinearMPC._solver_solve = _solver_solve
        return self

    def __exit__(self, *exc) -> None:
        LinearMPC._setup_solver, LinearMPC._solver_update, LinearMPC._solver_solve = self._orig

    def check(self) -> None:
        """Compare every kept QP's solution with the reference solve."""
        for mpc, Px, Ax, q, l, u, z in self.kept:
            P = sp.csc_matrix((Px, mpc._probe_P.indices, mpc._probe_P.indptr),
                              shape=mpc._probe_P.shape)
            A = sp.csc_matrix((Ax, mpc._probe_A.indices, mpc._probe_A.indptr),
                              shape=mpc._probe_A.shape).toarray()
            H = (P + sp.triu(P, 1).T).toarray()
            l, u = np.maximum(l, -1e30), np.minimum(u, 1e30)
            sense = np.zeros(l.size, np.int32)
            sense[l == u] = 5                      # equality rows: active and immutable
            x, _, flag, _ = daqp.solve(H, q, A, u, l, sense, primal_tol=1e-12)
            if flag <= 0:
                self.reference_failures += 1
                continue

            def J(v):
                return 0.5 * float(v @ (H @ v)) + float(q @ v)
            jref = J(np.asarray(x))
            self.gaps.append(abs(J(z) - jref) / max(abs(jref), 1.0))
            Az = A @ z
            self.violations.append(float(max(np.max(l - Az), np.max(Az - u), 0.0)))
        self.kept.clear()


def fly(sc: fm.Scenario, traj: fm.Trajectory, mode: str, solver: str, plant: str, speed: float,
        from_deg: float, gusts: str, every: int) -> dict[str, float]:
    s = sc.with_(controller=dataclasses.replace(sc.controller, qp_solver=solver),
                 simulation=dataclasses.replace(
                     sc.simulation, plant=plant, gusts=gusts, seed=3,
                     wind=fm.Wind.from_meteo(speed, math.radians(from_deg))))
    with _Probe(every) as probe:
        res, m = fm.run_case(s, traj, mode)
    probe.check()
    ms = 1e3 * res.solve_s
    qp = 1e6 * np.asarray(probe.times)
    return {"median": float(np.median(ms)), "p99": float(np.percentile(ms, 99)),
            "qp_median": float(np.median(qp)), "qp_p99": float(np.percentile(qp, 99)),
            "max_iter": int(np.count_nonzero(res.status == fm.SolverStatus.MAX_ITER)),
            "failures": int(m.solver_failures), "rms": m.path_error_rms_m,
            "completed": m.completed, "checked": len(probe.gaps),
            "gap": max(probe.gaps, default=float("nan")),
            "violation": max(probe.violations, default=float("nan")),
            "reference_failures": probe.reference_failures}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the path mode only")
    ap.add_argument("--only", choices=("all", "3dof", "6dof"), default="all",
                    help="one plant's case only")
    ap.add_argument("--exact-every", type=int, default=0, metavar="K",
                    help="compare every K-th QP with a high-accuracy solve (0: none)")
    ap.add_argument("--markdown", metavar="PAGE", default=None,
                    help="also write the table as a results page (docs/results/qp-solvers.md)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    rows: list[str] = []
    sc = fm.load_scenario("paper")
    traj = fm.plan_scenario(sc)
    modes = ("path",) if args.quick else MODES
    cases = [c for c in CASES if args.only in ("all", c[0])]
    exact = args.exact_every > 0
    print(f"{'plant':5} {'wind':8} {'gusts':9} {'mode':13} {'solver':6} {'step ms':>6} "
          f"{'p99':>6} {'QP µs':>7} {'p99':>7} {'max-it':>6} {'fail':>4} {'rms m':>7}"
          + (f" {'checked':>7} {'obj gap':>8} {'viol':>8}" if exact else ""))
    with threadpool_limits(limits=1, user_api="blas"):
        for plant, speed, from_deg, gusts in cases:
            for mode in modes:
                r = {}
                for solver in SOLVERS:
                    r[solver] = x = fly(sc, traj, mode, solver, plant, speed, from_deg, gusts,
                                        args.exact_every)
                    rows.append(f"| {plant} | {speed:g} m/s from {from_deg:g}° | {gusts} | {mode} "
                                f"| {solver} | {x['median']:.3f} | {x['p99']:.3f} "
                                f"| {x['qp_median']:.1f} | {x['qp_p99']:.1f} | {x['max_iter']} "
                                f"| {x['failures']} | {x['rms']:.4f} | {x['completed']} | "
                                + (f"{x['checked']} | {x['gap']:.1e} | {x['violation']:.1e} |"
                                   if exact else "– | – | – |"))
                    print(f"{plant:5} {f'{speed:g}@{from_deg:g}':8} {gusts:9} {mode:13} "
                          f"{solver:6} {x['median']:6.3f} {x['p99']:6.3f} {x['qp_median']:7.1f} "
                          f"{x['qp_p99']:7.1f} {x['max_iter']:6d} {x['failures']:4d} "
                          f"{x['rms']:7.4f}"
                          + (f" {x['checked']:7d} {x['gap']:8.1e} {x['violation']:8.1e}"
                             if exact else "")
                          + ("" if x["completed"] else "  (not completed)")
                          + (f"  ({x['reference_failures']} reference solves failed)"
                             if x["reference_failures"] else ""), flush=True)
                ratio = (f"step {r['daqp']['p99'] / r['osqp']['p99']:.2f}, "
                         f"QP {r['daqp']['qp_p99'] / r['osqp']['qp_p99']:.2f}")
                rows.append(f"| {plant} | | | {mode} | p99 daqp / osqp | {ratio} "
                            "| | | | | | | | | | |")
                print(f"{'':42} p99 daqp / osqp: {ratio}", flush=True)
    if args.markdown:
        from results_page import header, write      # this script's folder is on sys.path

        cols = ("| plant | wind | gusts | mode | solver | step median [ms] | step p99 [ms] "
                "| QP median [µs] | QP p99 [µs] | steps at iteration limit | failures "
                "| path rms [m] | completed | QPs checked | objective gap max "
                "| violation max |")
        write(args.markdown, "\n".join([
            header("The QP solvers: DAQP and OSQP", "bench_qp.py", None,
                   time.perf_counter() - t0),
            __doc__.split("\n\n", 1)[1].split("\nthen the ratios")[0].strip(), "",
            cols, "|" + "---|" * (cols.count("|") - 1), *rows]))


if __name__ == "__main__":
    main()
