"""Speed of the tracking MPC, and a nonlinear MPC of the same problem for comparison.

Run: ``python benchmarks/bench_mpc.py [--quick] [--no-nmpc] [--study | --study-only]``
(the NMPC comparison needs CasADi: ``pip install -e ".[bench]"``).

Prints, for the default controller on the paper scenario (3-DOF plant):

* one controller step (wind estimate, re-timing, Voronoi cell selection, QP update and
  solve): median and 99th percentile, wall clock and thread CPU time (targets: 0.2 ms
  median, 1 ms p99; on a shared machine the wall p99 also counts the time slices other
  processes take, which the CPU time does not);
* the whole paper scenario in closed loop (about 14,600 steps), wall time (target 10 s);
* the step time against the horizon ``N_p`` (7, 20, 50) and the number of linearization
  points ``N_l`` (10, 100, 1000);
* a nonlinear MPC of the same tracking problem (same horizon, steps, RK4 model with the
  wind, weights, Riccati terminal cost, input boxes and rate limits), built with CasADi
  and solved by IPOPT with a warm start, timed per step on the same flight; and the ratio.

``--study`` also flies the ablation table of the README (each default choice switched
off in turn, with and without 5 m/s of wind from the east).
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import importlib.util
import json
import time

import numpy as np

from flatmpc.sim.runner import make_plant, run_case
from flatmpc.settings.limits import Limits
from flatmpc.control.mpc import TrackingMPC
from flatmpc.planning.planner import plan
from flatmpc.settings.controller import ControllerSettings
from flatmpc.formats.scenario_file import load_scenario
from flatmpc.sim.loop import simulate
from flatmpc.settings.wind import Wind


def _paper():
    sc = load_scenario("paper")
    return sc, plan(sc.mission, sc.limits, sc.planner).trajectory


def time_steps(traj, limits: Limits, settings: ControllerSettings, n_steps: int,
               wind: Wind = Wind()) -> tuple[np.ndarray, np.ndarray, TrackingMPC]:
    """Fly ``n_steps`` of the closed loop; per-step (wall, cpu) seconds of ``controller.step``."""
    ctrl = TrackingMPC(traj, limits, settings)
    sc = load_scenario("paper")
    plant = make_plant(sc.with_(simulation=dataclasses.replace(sc.simulation, wind=wind)))
    t0 = traj.t0
    x0 = traj.state(t0)[0]
    plant.reset(np.array([x0[0], x0[1], traj.altitude]), float(x0[2]), float(traj.input(t0)[0, 0]))
    ctrl.reset(t0, plant.output(), np.array([float(traj.input(t0)[0, 0]), 0.0]))
    wall, cpu = timed_loop(ctrl, plant, t0, settings.Te, n_steps)
    return wall, cpu, ctrl


def timed_loop(ctrl, plant, t0: float, Te: float, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Fly ``n_steps`` from the current (reset) state; per-step (wall, thread CPU) seconds of
    ``ctrl.step`` (the plant is not timed)."""
    wall = np.empty(n_steps)
    cpu = np.empty(n_steps)
    pc, tt = time.perf_counter, time.thread_time
    for k in range(n_steps):
        y = plant.output()
        a, b = pc(), tt()
        u = ctrl.step(t0 + k * Te, y)
        cpu[k] = tt() - b
        wall[k] = pc() - a
        plant.step(u, Te)
    return wall, cpu


def _ms(a: np.ndarray) -> str:
    return f"median {1e3 * np.median(a):.3f} ms, p99 {1e3 * np.percentile(a, 99):.3f} ms"


# --------------------------------------------------------------------------- NMPC
class CasadiNMPC:
    """The same tracking problem as a nonlinear program (multiple shooting, IPOPT).

    Decision variables ``x_1..x_N``, ``u_0..u_{N−1}``; dynamics by one RK4 step of (8.35)
    with the wind per stage (the steps of the linear MPC); cost
    ``Σ_{k=1}^{N−1} ‖x_k − x_k^ref‖²_Q + ‖x_N − x_N^ref‖²_P + Σ ‖u_k − u_k^ref‖²_R`` plus
    the same input-rate penalty; input boxes, ``|u_0 − u_prev| <= rate·Te`` and
    ``|u_k − u_{k−1}| <= rate·h``. The reference, P and the wind are parameters; the
    previous solution warm-starts the next solve.
    """

    def __init__(self, settings: ControllerSettings, limits: Limits) -> None:
        import casadi as ca

        s = settings
        N = s.horizon
        h = np.asarray(s.stage_dts, float)
        g = 9.81
        X = ca.SX.sym("X", 3, N)
        U = ca.SX.sym("U", 2, N)
        x0 = ca.SX.sym("x0", 3)
        up = ca.SX.sym("up", 2)
        XR = ca.SX.sym("XR", 3, N + 1)
        UR = ca.SX.sym("UR", 2, N)
        P = ca.SX.sym("P", 3, 3)
        w = ca.SX.sym("w", 2)

        def f(x, u):
            return ca.vertcat(u[0] * ca.cos(x[2]) + w[0], u[0] * ca.sin(x[2]) + w[1],
                              g * ca.tan(u[1]) / u[0])

        Q = ca.diag(ca.DM(s.Q))
        R = ca.diag(ca.DM(s.R))
        S = np.asarray(s.rate_weight, float)
        J = 0
        cons = []
        lbg, ubg = [], []
        xk = x0
        rate = np.asarray(limits.du_max, float)
        for k in range(N):
            u = U[:, k]
            hk = float(h[k])
            k1 = f(xk, u)
            k2 = f(xk + hk / 2 * k1, u)
            k3 = f(xk + hk / 2 * k2, u)
            k4 = f(xk + hk * k3, u)
            cons.append(X[:, k] - (xk + hk / 6 * (k1 + 2 * k2 + 2 * k3 + k4)))
            lbg += [0.0] * 3
            ubg += [0.0] * 3
            du = u - (up if k == 0 else U[:, k - 1])
            dtk = s.Te if k == 0 else float(h[k - 1])
            cons.append(du)
            lbg += list(-rate * dtk)
            ubg += list(rate * dtk)
            J += ca.mtimes([du.T, ca.diag(ca.DM(S / dtk)), du])
            e = u - UR[:, k]
            J += ca.mtimes([e.T, R, e])
            ex = X[:, k] - XR[:, k + 1]
            J += ca.mtimes([ex.T, (P if k == N - 1 else Q), ex])
            xk = X[:, k]
        z = ca.vertcat(ca.reshape(X, -1, 1), ca.reshape(U, -1, 1))
        p = ca.vertcat(x0, up, ca.reshape(XR, -1, 1), ca.reshape(UR, -1, 1), ca.reshape(P, -1, 1), w)
        self.solver = ca.nlpsol("nmpc", "ipopt", {"x": z, "p": p, "f": J, "g": ca.vertcat(*cons)},
                                {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes",
                                 "ipopt.warm_start_init_point": "yes", "ipopt.tol": 1e-8})
        self.lbg, self.ubg = np.array(lbg), np.array(ubg)
        lbx = np.concatenate([np.full(3 * N, -np.inf), np.tile(limits.u_min, N)])
        ubx = np.concatenate([np.full(3 * N, np.inf), np.tile(limits.u_max, N)])
        self.lbx, self.ubx = lbx, ubx
        self.N = N
        self.z0: np.ndarray | None = None

    def solve(self, x0, u_prev, x_ref, u_ref, P, w) -> tuple[np.ndarray, float]:
        N = self.N
        if self.z0 is None:
            self.z0 = np.concatenate([x_ref[1:].ravel(), u_ref.ravel()])
        # CasADi flattens column-major: a (3, N+1) column per stage = x_ref (N+1, 3) row-major
        p = np.concatenate([x0, u_prev, x_ref.ravel(), u_ref.ravel(), P.ravel(order="F"), w])
        t = time.perf_counter()
        r = self.solver(x0=self.z0, p=p, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        dt = time.perf_counter() - t
        z = np.asarray(r["x"]).ravel()
        self.z0 = z
        U = z[3 * N:].reshape(N, 2)
        return U[0], dt


def bench_nmpc(traj, limits: Limits, settings: ControllerSettings, n_steps: int) -> np.ndarray:
    """Per-step IPOPT times of :class:`CasadiNMPC` along the linear MPC's own flight."""
    ctrl = TrackingMPC(traj, limits, settings)
    nmpc = CasadiNMPC(settings, limits)
    sc = load_scenario("paper")
    plant = make_plant(sc)
    t0 = traj.t0
    x0 = traj.state(t0)[0]
    va0 = float(traj.input(t0)[0, 0])
    plant.reset(np.array([x0[0], x0[1], traj.altitude]), float(x0[2]), va0)
    ctrl.reset(t0, plant.output(), np.array([va0, 0.0]))
    times = np.empty(n_steps)
    diff = np.empty(n_steps)
    N = settings.horizon
    for k in range(n_steps):
        y = plant.output()
        u_prev = ctrl.u_prev.copy()
        u = ctrl.step(t0 + k * settings.Te, y)
        xr, ur = (a.copy() for a in ctrl.last_reference)
        xr[:, 2] += 2 * np.pi * np.round((y[2] - xr[0, 2]) / (2 * np.pi))
        P = ctrl.horizon(N).P if ctrl.horizon(N).P is not None else np.diag(settings.Q)
        un, times[k] = nmpc.solve(y[:3], u_prev, xr, ur[:N], P, ctrl.wind_estimate)
        diff[k] = np.max(np.abs(un - u) / np.array([1.0, 0.1]))
        plant.step(u, settings.Te)
    print(f"  NMPC vs linear MPC first move: median |Δ| {np.median(diff):.2e} (v_a m/s, Φ/0.1 rad)")
    return times


# --------------------------------------------------------------------------- study
#: The row "literal" flies the ``paper-literal`` scenario's own controller settings.
LITERAL = "paper-literal"
ABLATIONS = [("default", {}), ("literal (paper-literal)", LITERAL),
             ("prediction_dt = Te = 0.01 s (0.2 s horizon)", {"prediction_dt": 0.01}),
             ("prediction_dt = 0.1 s", {"prediction_dt": 0.1}),
             ("prediction_dt = 0.25 s", {"prediction_dt": 0.25}),
             ("prediction_dt = 1.0 s", {"prediction_dt": 1.0}),
             ("terminal = none", {"terminal": "none"}),
             ("prediction_dt = Te, terminal = none", {"prediction_dt": 0.01, "terminal": "none"}),
             ("wind_model = false", {"wind_model": False}),
             ("wind_reference = false", {"wind_reference": False}),
             ("timing = nominal", {"timing": "nominal"}),
             ("affine = cell (8.14)", {"affine": "cell"}),
             ("discretization = euler", {"discretization": "euler"}),
             ("model = time-varying", {"model": "time-varying"}),
             ("rate_weight = 0", {"rate_weight": (0.0, 0.0)}),
             ("rate_weight = (1e6, 1e5)", {"rate_weight": (1e6, 1e5)}),
             ("rate_penalty = absolute", {"rate_penalty": "absolute"}),
             ("reference_input = hold", {"reference_input": "hold"}),
             ("n_lin = 50", {"n_lin": 50}), ("n_lin = 200", {"n_lin": 200}),
             ("n_lin = 1000", {"n_lin": 1000}),
             ("gust_decay_s = 0 (mean wind in the model)", {"gust_decay_s": 0.0}),
             ("tracking_retime = inf", {"tracking_retime": float("inf")}),
             ("Q_frame = world, Q = (100, 100, 0.1) (the chapter's)",
              {"Q_frame": "world", "Q": (100.0, 100.0, 0.1)})]


def study(sc, traj) -> None:
    print("\nablation (paper scenario, 3-DOF plant, estimated wind; each row changes the default):")
    print(f"{'controller':38s} {'wind':>10s} {'done':>5s} {'path rms':>9s} {'path max':>9s} "
          f"{'track rms':>9s} {'wp miss':>8s} {'rate':>5s} {'box':>5s}")
    for wind in (Wind.from_meteo(5.0, np.pi / 2), Wind()):
        for label, change in ABLATIONS:
            cs = (load_scenario(change).controller if isinstance(change, str)
                  else dataclasses.replace(sc.controller, **change))
            s = sc.with_(controller=cs, simulation=dataclasses.replace(sc.simulation, wind=wind))
            _, m = run_case(s, traj)
            print(f"{label:38s} {('5@90' if wind.speed else 'none'):>10s} {m.completed!s:>5s} "
                  f"{_m(m.path_error_rms_m):>9s} {_m(m.path_error_max_m):>9s} "
                  f"{_m(m.tracking_error_rms_m):>9s} {_m(m.max_waypoint_miss_m):>8s} "
                  f"{m.rate_violation_max:5.2g} {m.input_violation_max:5.2g}", flush=True)


def _m(v: float) -> str:
    """Metres: four decimals below 1 m (the default controller's errors are millimetres)."""
    return f"{v:.4f}" if abs(v) < 1 else f"{v:.3f}" if abs(v) < 100 else f"{v:.1f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps per measurement")
    ap.add_argument("--no-nmpc", action="store_true", help="skip the CasADi/IPOPT comparison")
    ap.add_argument("--study", action="store_true", help="also fly the ablation table")
    ap.add_argument("--study-only", action="store_true", help="only fly the ablation table")
    a = ap.parse_args()
    n = 1500 if a.quick else 4000
    sc, traj = _paper()
    s = sc.controller
    if a.study_only:
        study(sc, traj)
        return
    print(f"paper reference: {traj.duration:.1f} s, {traj.length:.0f} m; controller: Np={s.horizon}, "
          f"prediction_dt={s.prediction_dt}, N_l={s.n_lin}, {s.discretization}, terminal={s.terminal}")
    gc.collect()
    wall, cpu, ctrl = time_steps(traj, sc.limits, s, n)
    print(f"controller step ({n} steps, no wind):  wall {_ms(wall)};  cpu {_ms(cpu)}")
    wall_w, cpu_w, _ = time_steps(traj, sc.limits, s, n, Wind.from_meteo(5.0, np.pi / 2))
    print(f"controller step ({n} steps, 5@90):     wall {_ms(wall_w)};  cpu {_ms(cpu_w)}")
    print(f"  QP: {ctrl.mpc.n_var} variables, {ctrl.mpc.n_con} constraints")
    t = time.perf_counter()
    ctrl2 = TrackingMPC(traj, sc.limits, s)
    t_setup = time.perf_counter() - t
    res = simulate(traj, ctrl2, make_plant(sc), s.Te)
    print(f"whole paper closed loop: {res.steps} steps in {res.wall_s:.2f} s wall "
          f"(controller setup {t_setup:.2f} s)")
    print("step time vs horizon N_p (prediction_dt 0.5 s):")
    for N in (7, 20, 50):
        w_, c_, _ = time_steps(traj, sc.limits, dataclasses.replace(s, horizon=N), n // 2)
        print(f"  N_p = {N:3d}: wall {_ms(w_)};  cpu {_ms(c_)}")
    print("step time vs linearization points N_l:")
    for nl in (10, 100, 1000):
        w_, c_, _ = time_steps(traj, sc.limits, dataclasses.replace(s, n_lin=nl), n // 2)
        print(f"  N_l = {nl:5d}: wall {_ms(w_)};  cpu {_ms(c_)}")
    if not a.no_nmpc and importlib.util.find_spec("casadi") is None:
        print("NMPC comparison skipped: CasADi is not installed (pip install -e \".[bench]\")")
        a.no_nmpc = True
    if not a.no_nmpc:
        m = 150 if a.quick else 400
        tn = bench_nmpc(traj, sc.limits, s, m)
        print(f"nonlinear MPC, CasADi + IPOPT ({m} steps): {_ms(tn)}; "
              f"ratio of medians NMPC / linear MPC step = {np.median(tn) / np.median(wall):.0f}")
    if a.study:
        study(sc, traj)
    print(json.dumps({"step_ms_median": 1e3 * float(np.median(wall)),
                      "step_ms_p99": 1e3 * float(np.percentile(wall, 99)),
                      "step_cpu_ms_median": 1e3 * float(np.median(cpu)),
                      "step_cpu_ms_p99": 1e3 * float(np.percentile(cpu, 99)),
                      "closed_loop_wall_s": float(res.wall_s)}))


if __name__ == "__main__":
    main()
