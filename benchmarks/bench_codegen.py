"""One controller step in C, in Python and in do-mpc, measured in one run.

Run: ``python benchmarks/bench_codegen.py [--modes tracking,path,speed-linear]
[--qp-solvers daqp,osqp] [--check-termination 10] [--no-dompc] [--json F] [--markdown PAGE]`` (do-mpc:
``pip install do-mpc``, in the ``bench`` extra).

The case is the README's: the paper reference on the 3-DOF plant under 5 m/s from the
east, started on the reference. For each exported mode it

1. generates and builds the C project (``flatmpc codegen``; CMake, the compiler's
   Release flags) in a temporary directory and runs its benchmark program
   (``build/flatmpc_bench 3``: three flights of the reference in C, every step timed with
   ``CLOCK_MONOTONIC``): the C step's median and p99 [µs];
2. flies the same case with the Python controller (``run_case``): the step's median and
   p99 (``solve_ms_*``: the whole step, wind to command);
3. flies it with the compiled controller through the Python simulator (ctypes), which
   also times the call from Python, and compares the two flights' metrics;
4. flies the compiled controller (generated for the 6-DOF plant's turn gain) on the 6-DOF
   plant in 4 m/s from the north-east with moderate turbulence (seed 1), timed through
   ctypes: the realistic case, where a step's QP takes tens of iterations.

All of it for each QP solver (``controller.qp_solver``), and for OSQP for each value of
``controller.osqp_check_termination`` given (its termination test every N iterations).

Then a do-mpc controller of the same problem (the nonlinear 3-DOF model (8.35) with the
wind as a known parameter, 20 stages over the same 9 s, the same Q (with ``Q_frame =
"path"`` in the frame of each stage's reference ground track), R and rate weights,
input boxes, IPOPT through CasADi, its default warm start) flies the first 10 s of the
same case at the same Te = 0.01 s; its ``make_step`` is timed.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from flatmpc.codegen import CompiledController, build, generate
from flatmpc.planning.planner import plan
from flatmpc.sim.runner import make_plant, run_case
from flatmpc.formats.scenario_file import load_scenario
from flatmpc.settings.wind import parse_wind


def _case():
    sc = load_scenario("paper")
    sc = sc.with_(simulation=dataclasses.replace(sc.simulation, wind=parse_wind("5@90")))
    return sc, plan(sc.mission, sc.limits, sc.planner).trajectory


def c_bench(project: Path) -> dict[str, float]:
    r = subprocess.run([str(project / "build" / "flatmpc_bench"), "3"], capture_output=True,
                       text=True, check=True)
    med = float(re.search(r"^median ([0-9.]+) us$", r.stdout, re.M).group(1))
    p99 = float(re.search(r"^p99 ([0-9.]+) us$", r.stdout, re.M).group(1))
    rms = float(re.search(r"rms ([0-9.]+) m", r.stdout).group(1))
    return {"median_us": med, "p99_us": p99, "distance_rms_m": rms}


def dompc_steps(sc, traj, seconds: float = 10.0) -> dict[str, float]:
    """do-mpc's ``make_step`` on the first ``seconds`` of the case (see the module notes)."""
    import casadi as ca
    import do_mpc

    from flatmpc.control.mpc.discretize import air_relative_reference
    from flatmpc.control.mpc import WindTiming, controller_sampler

    c = sc.controller
    w = sc.simulation.wind.vector
    g = float(traj.system.g)
    n = int(c.horizon)
    dt = float(np.sum(c.stage_dts)) / n                 # uniform steps over the same span
    model = do_mpc.model.Model("continuous")
    px = model.set_variable("_x", "px")
    py = model.set_variable("_x", "py")
    psi = model.set_variable("_x", "psi")
    va = model.set_variable("_u", "va")
    phi = model.set_variable("_u", "phi")
    ref = {k: model.set_variable("_tvp", k) for k in ("xr", "yr", "psir", "var", "phir", "chir")}
    model.set_rhs("px", va * ca.cos(psi) + w[0])
    model.set_rhs("py", va * ca.sin(psi) + w[1])
    model.set_rhs("psi", g * ca.tan(phi) / va)
    model.setup()
    mpc = do_mpc.controller.MPC(model)
    mpc.settings.n_horizon = n
    mpc.settings.t_step = dt
    mpc.settings.state_discretization = "collocation"
    mpc.settings.store_full_solution = False
    mpc.settings.nlpsol_opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes"}
    Q, R = c.Q, c.R
    ex, ey = px - ref["xr"], py - ref["yr"]
    if c.Q_frame == "path":      # along and across the reference's ground track χ_ref
        ea = ca.cos(ref["chir"]) * ex + ca.sin(ref["chir"]) * ey
        ec = -ca.sin(ref["chir"]) * ex + ca.cos(ref["chir"]) * ey
        e = Q[0] * ea ** 2 + Q[1] * ec ** 2 + Q[2] * (psi - ref["psir"]) ** 2
    else:
        e = Q[0] * ex ** 2 + Q[1] * ey ** 2 + Q[2] * (psi - ref["psir"]) ** 2
    mpc.set_objective(mterm=e, lterm=e + R[0] * (va - ref["var"]) ** 2 + R[1] * (phi - ref["phir"]) ** 2)
    mpc.set_rterm(va=c.rate_weight[0] / dt, phi=c.rate_weight[1] / dt)
    lim = sc.limits
    mpc.bounds["lower", "_u", "va"] = lim.airspeed_min
    mpc.bounds["upper", "_u", "va"] = lim.airspeed_max
    mpc.bounds["lower", "_u", "phi"] = -lim.bank
    mpc.bounds["upper", "_u", "phi"] = lim.bank
    tvp = mpc.get_tvp_template()
    # the same wind-aware reference at the same wind-feasible timing as flatmpc's controllers
    sampler = controller_sampler(traj, c)
    timing = WindTiming(sampler, sc.limits)
    timing.update(w)
    t_now = [traj.t0]

    def ref_at(tau, offsets):
        taus = timing.advance(tau, offsets)
        taus[0] = tau
        return sampler.reference(taus, w, *timing.rate(taus))

    def tvp_fun(t):
        xr, ur = ref_at(t_now[0], dt * np.arange(n + 1))
        for k in range(n + 1):
            tvp["_tvp", k, "xr"], tvp["_tvp", k, "yr"], tvp["_tvp", k, "psir"] = xr[k]
            tvp["_tvp", k, "var"], tvp["_tvp", k, "phir"] = ur[k]
            tvp["_tvp", k, "chir"] = np.arctan2(ur[k, 0] * np.sin(xr[k, 2]) + w[1],
                                                ur[k, 0] * np.cos(xr[k, 2]) + w[0])
        return tvp

    mpc.set_tvp_fun(tvp_fun)
    mpc.setup()
    plant = make_plant(sc)
    t0 = traj.t0
    xr0, ur0 = air_relative_reference(traj.system, traj.flags(np.array([t0]), 2), w,
                                      traj.state(np.array([t0])))
    plant.reset(np.array([xr0[0, 0], xr0[0, 1], 150.0]), float(xr0[0, 2]), float(ur0[0, 0]))
    x0 = np.array(xr0[0])
    mpc.x0 = x0
    mpc.u0 = ur0[0]
    mpc.set_initial_guess()
    times, errs = [], []
    Te = float(c.Te)
    for k in range(int(seconds / Te)):
        if k:
            t_now[0] = float(timing.advance(t_now[0], Te))
        y = plant.output()
        s = time.perf_counter()
        u = mpc.make_step(np.asarray(y[:3], float).reshape(3, 1)).ravel()
        times.append(time.perf_counter() - s)
        plant.step(u, Te)
        xr, _ = ref_at(float(timing.advance(t_now[0], Te)), np.zeros(1))
        errs.append(float(np.hypot(*(plant.output()[:2] - xr[0, :2]))))
    return {"median_ms": 1e3 * statistics.median(times),
            "p99_ms": 1e3 * float(np.percentile(times, 99)), "steps": len(times),
            "tracking_rms_m": float(np.sqrt(np.mean(np.square(errs)))),
            "dt_pred": dt, "version": do_mpc.__version__}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", default="tracking,path,speed-linear")
    ap.add_argument("--qp-solvers", default="daqp,osqp",
                    help="values of controller.qp_solver to measure")
    ap.add_argument("--check-termination", default="10",
                    help="values of controller.osqp_check_termination to measure (OSQP)")
    ap.add_argument("--no-dompc", action="store_true")
    ap.add_argument("--dompc-seconds", type=float, default=10.0)
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--markdown", metavar="PAGE",
                    help="also write the tables as a results page (docs/results/c-export.md)")
    a = ap.parse_args(argv)
    t_start = time.perf_counter()
    sc0, traj = _case()
    out: dict[str, dict] = {}
    modes = [m for m in a.modes.split(",") if m]
    cases = [(q, int(ct), m) for q in a.qp_solvers.split(",") if q
             for ct in (a.check_termination.split(",") if q == "osqp" else ["10"]) if ct
             for m in modes]
    with tempfile.TemporaryDirectory() as tmp:
        for solver, ct, mode in cases:
            sc = sc0.with_(controller=dataclasses.replace(
                sc0.controller, qp_solver=solver, osqp_check_termination=ct))
            tag = f"{solver}, check_termination={ct}" if solver == "osqp" else solver
            d = Path(tmp) / f"{mode}-{solver}-{ct}"
            t = time.perf_counter()
            generate(sc, traj, mode, d)
            build(d)
            t_build = time.perf_counter() - t
            cb = c_bench(d)
            _, m_py = run_case(sc, traj, mode)
            _, m_c = run_case(sc, traj, mode,
                              controller_factory=lambda s, tr, d=d: CompiledController(d, tr))
            diff = max(abs(getattr(m_py, k) - getattr(m_c, k)) for k in
                       ("path_error_rms_m", "path_error_max_m", "tracking_error_rms_m",
                        "max_waypoint_miss_m"))
            # the same compiled controller on the 6-DOF plant in turbulence (generated for
            # that plant's turn gain), timed through ctypes
            sc6 = sc.with_(simulation=dataclasses.replace(
                sc.simulation, plant="6dof", wind=parse_wind("4@45"), gusts="moderate", seed=1))
            d6 = Path(tmp) / f"{mode}-{solver}-{ct}-6dof"
            generate(sc6, traj, mode, d6)
            build(d6)
            r6, m6 = run_case(sc6, traj, mode,
                              controller_factory=lambda s, tr, d=d6: CompiledController(d, tr))
            s6 = 1e6 * r6.solve_s
            turb = {"median_us": float(np.median(s6)), "p99_us": float(np.percentile(s6, 99)),
                    "path_error_rms_m": m6.path_error_rms_m}
            out[f"{mode}, {tag}"] = {"c": cb, "c_6dof_turbulence_via_ctypes": turb,
                         "generate_and_build_s": t_build,
                         "python": {"median_ms": m_py.solve_ms_median, "p99_ms": m_py.solve_ms_p99,
                                    "path_error_rms_m": m_py.path_error_rms_m},
                         "c_via_ctypes": {"median_ms": m_c.solve_ms_median,
                                          "p99_ms": m_c.solve_ms_p99,
                                          "path_error_rms_m": m_c.path_error_rms_m},
                         "metrics_max_abs_diff_m": diff}
            print(f"{mode:12s} {tag:28s}: C {cb['median_us']:6.1f} us median, p99 {cb['p99_us']:6.1f} us | "
                  f"Python {1e3 * m_py.solve_ms_median:6.1f} us, p99 {1e3 * m_py.solve_ms_p99:6.1f} us | "
                  f"C by ctypes {1e3 * m_c.solve_ms_median:5.1f} us | metrics differ by {diff:.2g} m "
                  f"(generate + build {t_build:.1f} s) | 6-DOF 4 m/s moderate, C by ctypes "
                  f"{turb['median_us']:.1f} us median, p99 {turb['p99_us']:.1f} us", flush=True)
    if not a.no_dompc:
        try:
            r = dompc_steps(sc, traj, a.dompc_seconds)
        except ImportError as e:
            print(f"do-mpc: not installed ({e}); pip install do-mpc", file=sys.stderr)
        else:
            out["do-mpc"] = r
            print(f"do-mpc {r['version']} (IPOPT, collocation stages of {r['dt_pred']:.2f} s, "
                  f"{r['steps']} steps): median {r['median_ms']:.1f} ms, p99 {r['p99_ms']:.1f} ms; "
                  f"tracking rms {r['tracking_rms_m']:.3f} m over {a.dompc_seconds:g} s")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2) + "\n")
    if a.markdown:
        from results_page import write              # this script's folder is on sys.path

        write(a.markdown, _page(out, argv, time.perf_counter() - t_start))
    return 0


def _page(out: dict, argv, wall: float) -> str:
    """The results page of one run: the step of every exported controller, in C, through
    ctypes and in Python, its agreement with the Python controller, and do-mpc's step."""
    from results_page import header
    dm = out.get("do-mpc")
    lines = [header("The exported C controller", "bench_codegen.py", argv, wall,
                    ("numpy", "daqp", "osqp", "do-mpc")),
             "The paper case is the paper reference on the 3-DOF plant under 5 m/s from the "
             "east, started on the reference; the C step is timed inside C "
             "(`build/flatmpc_bench 3`, `CLOCK_MONOTONIC`), the Python step is the whole "
             "step of the same controller in Python (`solve_ms_*`). The turbulent case is "
             "the 6-DOF plant in 4 m/s from the north-east with moderate turbulence (seed 1), "
             "the compiled controller called through ctypes (the call from Python included). "
             "`metrics differ` is the largest difference of the path error rms and max, the "
             "tracking error and the waypoint miss between the compiled and the Python "
             "flights of the paper case.", "",
             "| mode | QP solver | C median [µs] | C p99 [µs] | Python median [µs] "
             "| Python p99 [µs] | C by ctypes median [µs] | metrics differ [m] "
             "| 6-DOF turbulence by ctypes median / p99 [µs] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for key, r in out.items():
        if key == "do-mpc":
            continue
        mode, tag = key.split(", ", 1)
        t6 = r["c_6dof_turbulence_via_ctypes"]
        lines.append(f"| {mode} | {tag} | {r['c']['median_us']:.1f} | {r['c']['p99_us']:.1f} "
                     f"| {1e3 * r['python']['median_ms']:.0f} | {1e3 * r['python']['p99_ms']:.0f} "
                     f"| {1e3 * r['c_via_ctypes']['median_ms']:.1f} "
                     f"| {r['metrics_max_abs_diff_m']:.1g} "
                     f"| {t6['median_us']:.1f} / {t6['p99_us']:.0f} |")
    if dm:
        lines += ["", f"do-mpc {dm['version']} (the nonlinear model, IPOPT, collocation "
                  f"stages of {dm['dt_pred']:.2f} s, the same reference and weights), "
                  f"{dm['steps']} steps: median {dm['median_ms']:.2f} ms, "
                  f"p99 {dm['p99_ms']:.2f} ms."]
        for key, r in out.items():
            if key.startswith("tracking, "):
                lines.append(f"- tracking, {key.split(', ', 1)[1]}: do-mpc's median step is "
                             f"{1e3 * dm['median_ms'] / r['c']['median_us']:.0f}× the C step's "
                             f"and {dm['median_ms'] / r['python']['median_ms']:.0f}× the Python "
                             f"step's.")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
