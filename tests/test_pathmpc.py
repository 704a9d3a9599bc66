"""Path-following MPC modes (8.20)–(8.34): equivalences, the α column and search, the
adaptive horizon, the capture of a far start, and closed loop under wind against L1.

The closed-loop tests fly the first ``SHORT_S`` seconds of the paper reference (its first
turn and first waypoint) on the 3-DOF plant with the default controller; the comparison
on the whole paper flight and the chapter's far start are one ``slow`` test.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flatmpc.errors import ScenarioError
from flatmpc.control.l1 import L1Guidance
from flatmpc.control.mpc.discretize import air_relative_reference
from flatmpc.sim.metrics import compute_metrics, path_distance, polyline_distance
from flatmpc.control.modes import make_controller
from flatmpc.control.mpc import PathMPC, PathSettings, SpeedLinearMPC, SpeedMPC
from flatmpc.sim.plant import UAV3DOFPlant
from flatmpc.sim.loop import simulate
from flatmpc.control.mpc.varsampling import alpha_linearization
from flatmpc.settings.wind import parse_wind
from tests._model import on_3dof

SHORT_S = 40.0          # s of the paper reference flown by the closed-loop tests (to past WP1)
TOL_U = 1e-4            # agreement of commands that solve the same QP (OSQP eps 1e-5)
TOL_TAU = 1e-9          # s, rounding on virtual times
WAYPOINT_MISS_M = 2.0   # largest waypoint miss accepted when starting on the path
WINDS = ("5@90", "8@225", "8@0")   # 5 m/s from the east, 8 m/s from two other directions
FAR_START = np.array([-30.0, -800.0, 150.0])    # the chapter's Fig. 8.9


#: The horizon the Remark 8.8 cases are written for: 7 uniform stages of 0.5 s.
_UNIFORM_7 = {"horizon": 7, "prediction_dt": 0.5}


def _scenario(paper_scenario, wind="0,0", **controller):
    sc = paper_scenario
    sc = sc.with_(simulation=dataclasses.replace(sc.simulation, wind=parse_wind(wind)))
    if controller:
        sc = sc.with_(controller=dataclasses.replace(sc.controller, **controller))
    return sc


def _plant(sc):
    lim = sc.limits
    return UAV3DOFPlant(wind=sc.simulation.wind, airspeed=(lim.airspeed_min, lim.airspeed_max),
                        bank=lim.bank)


def fly(controller, sc, traj, t_end=None, start=None):
    """Closed loop from the reference start crabbed into the wind (as ``flatmpc simulate``),
    or from ``start`` heading at the reference's start."""
    if start is None:
        t0 = np.array([traj.t0])
        xw, uw = air_relative_reference(traj.system, traj.flags(t0, traj.system.q),
                                        sc.simulation.wind.vector, traj.state(t0))
        lim = sc.limits
        heading = float(xw[0, 2])
        airspeed = float(np.clip(uw[0, 0], lim.airspeed_min, lim.airspeed_max))
    else:
        p0 = traj.flat(traj.t0)[0]
        heading, airspeed = math.atan2(p0[1] - start[1], p0[0] - start[0]), None
    res = simulate(traj, controller, _plant(sc), sc.controller.Te, t_end=t_end, start=start,
                   heading=heading, airspeed=airspeed)
    return res, compute_metrics(res, traj, sc.limits)


def _misses_in_window(res, traj):
    """Misses of the waypoints whose reference time the run's virtual time passed."""
    wt = np.asarray(traj.waypoint_times)[1:]
    wp = np.asarray(traj.waypoints)[1:, :2]
    passed = wt <= res.tau[-1]
    return polyline_distance(wp[passed], res.y[:, :2]) if passed.any() else np.zeros(0)


# --------------------------------------------------------------------------- settings
@pytest.mark.parametrize("kw, field", [
    ({"max_advance": 0.0}, "path.max_advance"),
    ({"capture_distance": -1.0}, "path.capture_distance"),
    ({"capture_distance": float("nan")}, "path.capture_distance"),
    ({"capture_max": 20.0}, "path.capture_max"),
    ({"capture_gain": 0.0}, "path.capture_gain"),
    ({"alpha_step": 0.2, "alpha_trust": 0.1}, "path.alpha_trust"),
    ({"alpha_tol": 0.05}, "path.alpha_tol"),
    ({"b2_form": "printed"}, "path.b2_form"),
    ({"horizon_rule": "sum"}, "path.horizon_rule"),
])
def test_bad_path_settings_name_the_field(kw, field):
    with pytest.raises(ScenarioError, match=field):
        PathSettings(**kw)


def test_modes_are_registered(paper_scenario, paper_trajectory):
    for mode, cls in (("path", PathMPC), ("speed", SpeedMPC), ("speed-linear", SpeedLinearMPC),
                      ("l1", L1Guidance)):
        assert isinstance(make_controller(mode, paper_scenario, paper_trajectory), cls)


def test_speed_linear_needs_a_positive_alpha_weight(paper_scenario, paper_trajectory):
    sc = _scenario(paper_scenario, alpha_weight=0.0)
    with pytest.raises(ScenarioError, match="controller.alpha_weight"):
        SpeedLinearMPC(paper_trajectory, sc.limits, on_3dof(sc.controller))


# --------------------------------------------------------------------------- equivalences
@pytest.mark.parametrize("affine", ["reference", "cell"])
def test_alpha_fixed_at_one_reproduces_the_path_mode(paper_scenario, paper_trajectory, affine):
    sc = _scenario(paper_scenario, "5@90", alpha_bounds=(1.0, 1.0), affine=affine)
    runs = {cls.name: fly(cls(paper_trajectory, sc.limits, on_3dof(sc.controller)), sc, paper_trajectory,
                          t_end=8.0)[0]
            for cls in (PathMPC, SpeedMPC, SpeedLinearMPC)}
    ref = runs["path"]
    for name in ("speed", "speed-linear"):
        r = runs[name]
        assert r.steps == ref.steps
        np.testing.assert_allclose(r.alpha, 1.0, atol=1e-6)
        np.testing.assert_allclose(r.u, ref.u, atol=TOL_U, err_msg=name)
        # commands agree to TOL_U, so positions, and with them τ_c, to ~1e-6 s
        np.testing.assert_allclose(r.tau, ref.tau, atol=1e-5, err_msg=name)


def test_virtual_time_is_monotone_bounded_and_recorded(paper_scenario, paper_trajectory):
    sc = _scenario(paper_scenario, "5@90")
    ctrl = PathMPC(paper_trajectory, sc.limits, on_3dof(sc.controller))
    res, m = fly(ctrl, sc, paper_trajectory, t_end=10.0)
    dtau = np.diff(res.tau)
    assert dtau.min() >= 0.0
    assert dtau.max() <= ctrl.path.max_advance * sc.controller.Te + TOL_TAU
    np.testing.assert_array_equal(res.tau_c, res.tau)       # re-timed every step (threshold 0)
    np.testing.assert_array_equal(res.alpha, 1.0)
    assert res.extras["path_distance_m"].max() < 1.0
    # on the path the closest point is where the reference says the vehicle is
    d = np.hypot(*(res.y[:, :2] - res.x_ref[:, :2]).T)
    np.testing.assert_allclose(d, res.extras["path_distance_m"], atol=1e-6)
    assert m.tracking_error_rms_m == pytest.approx(m.path_error_rms_m, abs=1e-3)


def test_threshold_policy_retimes_only_when_far(paper_scenario, paper_trajectory):
    sc = _scenario(paper_scenario, "5@90", retime_threshold=0.3)
    res, m = fly(PathMPC(paper_trajectory, sc.limits, on_3dof(sc.controller)), sc, paper_trajectory,
                 t_end=10.0)
    retimed = np.isfinite(res.tau_c)
    assert 0 < retimed[1:].sum() < res.steps - 1             # some steps did, some did not
    np.testing.assert_array_equal(res.tau_c[retimed], res.tau[retimed])
    assert np.diff(res.tau).min() >= 0.0
    assert m.path_error_max_m < 1.0


@pytest.mark.parametrize("cls", [PathMPC, SpeedLinearMPC])
def test_time_varying_cells_and_cell_affine_terms(paper_scenario, paper_trajectory, cls):
    sc = _scenario(paper_scenario, "5@90", model="time-varying", affine="cell")
    _, m = fly(cls(paper_trajectory, sc.limits, on_3dof(sc.controller)), sc, paper_trajectory,
                 t_end=6.0)
    assert m.solver_failures == 0 and m.path_error_max_m < 1.0
    assert m.input_violation_max == 0.0 and m.rate_violation_max == 0.0


# --------------------------------------------------------------------------- the α models
def test_speed_linear_alpha_column_is_the_taylor_b2_of_the_cell(paper_scenario, paper_trajectory):
    sc = _scenario(paper_scenario, "5@90")
    ctrl = SpeedLinearMPC(paper_trajectory, sc.limits, on_3dof(sc.controller))
    fly(ctrl, sc, paper_trajectory, t_end=1.0)
    st = ctrl.horizon(ctrl.N)
    tab = ctrl.models.table
    b2 = alpha_linearization(tab.system, tab.x[st.cells], tab.u[st.cells], 1.0, d=tab.wind).B2
    np.testing.assert_allclose(st.B[:, :, 2], b2 * st.h[:, None], rtol=1e-12)
    # ∂f_d/∂α stretches the step along the velocity: dt · f, independent of the 2π branch
    x2 = tab.x[st.cells].copy()
    x2[:, 2] += 2 * np.pi
    again = alpha_linearization(tab.system, x2, tab.u[st.cells], 1.0, d=tab.wind)
    np.testing.assert_allclose(again.B2, b2, atol=1e-12)
    chapter = alpha_linearization(tab.system, tab.x[st.cells], tab.u[st.cells], 1.0, d=tab.wind,
                                  form="chapter").B2
    chapter2 = alpha_linearization(tab.system, x2, tab.u[st.cells], 1.0, d=tab.wind,
                                   form="chapter").B2
    assert np.max(np.abs(chapter2 - chapter)) > 1.0     # the printed (8.32) moves with 2π


def test_speed_search_finds_the_minimum_of_the_cost(paper_scenario, paper_trajectory):
    sc = _scenario(paper_scenario, "8@225")
    ctrl = SpeedMPC(paper_trajectory, sc.limits, on_3dof(sc.controller),
                    path=PathSettings(alpha_search="probes"))
    res, _ = fly(ctrl, sc, paper_trajectory, t_end=12.0)
    a_star, j_star = float(res.alpha[-1]), ctrl.strategy.cost
    assert ctrl.strategy.evaluations in (3, 4)
    assert ctrl.strategy.cost_at(a_star) == pytest.approx(j_star, rel=1e-3, abs=1e-3)
    lo = max(a_star - ctrl.path.alpha_trust, ctrl.problem.alpha_bounds[0])
    hi = min(a_star + ctrl.path.alpha_trust, ctrl.problem.alpha_bounds[1])
    grid = np.linspace(lo, hi, 9)
    costs = np.array([ctrl.strategy.cost_at(a) for a in grid])
    assert j_star <= costs.min() * (1 + 1e-3) + 1e-3


#: OSQP run to convergence, for the comparisons of the envelope gradient with differences
#: of the optimal cost (these need the optimum, not OSQP's 1e-4 approximation of it; 1e-10
#: agrees to the same 1 % and takes 40 s in the cell case, 1e-8 0.9 s).
_TIGHT = {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iter": 50000, "polishing": True}


@pytest.mark.parametrize("affine", ["reference", "cell"])
def test_speed_gradient_is_the_derivative_of_the_optimal_cost(paper_scenario, paper_trajectory,
                                                             affine):
    """The gradient search's dJ*/dα (envelope theorem, one QP) against the difference of
    J*(α ± δ) from two more solves. A forward difference of the rate terms, whose weights
    are large, was off by a factor 2 here (and had the wrong sign after 20 s)."""
    sc = _scenario(paper_scenario, "8@225", affine=affine)
    ctrl = SpeedMPC(paper_trajectory, sc.limits, on_3dof(sc.controller), osqp_settings=_TIGHT,
                    path=PathSettings(alpha_search="gradient"))
    res, _ = fly(ctrl, sc, paper_trajectory, t_end=12.0)
    st = ctrl.strategy
    assert st.evaluations in (1, 2)
    a, d = float(res.alpha[-1]), 1e-7
    fd = (st.cost_at(a + d) - st.cost_at(a - d)) / (2 * d)
    assert abs(st.gradient - fd) <= 0.05 * abs(fd) + 5.0
    # and it is not the trivial zero: away from the optimum the slope is large
    a2 = a + 0.02
    assert abs(st.cost_at(a2 + d) - st.cost_at(a2 - d)) / (2 * d) > 1e5


@pytest.mark.parametrize("tol", [0.0, 0.01])
def test_speed_gradient_search_sits_at_the_minimum_of_the_cost(paper_scenario, paper_trajectory,
                                                               tol):
    """One QP a step (two on the curvature probe's) and a Newton step on α, taken when it
    is longer than ``alpha_deadband``: after 12 s under 8 m/s the least cost of a fine
    grid around the applied α is within the dead band (and the grid's step) of it."""
    sc = _scenario(paper_scenario, "8@225")
    ctrl = SpeedMPC(paper_trajectory, sc.limits, on_3dof(sc.controller),
                    path=PathSettings(alpha_search="gradient", alpha_deadband=tol))
    res, m = fly(ctrl, sc, paper_trajectory, t_end=12.0)
    st = ctrl.strategy
    assert st.evaluations in (1, 2)
    a_star = float(res.alpha[-1])
    grid = a_star + np.linspace(-0.03, 0.03, 25)
    costs = np.array([st.cost_at(a) for a in grid])
    assert abs(grid[np.argmin(costs)] - a_star) <= tol + 0.0025
    assert m.path_error_max_m < 0.1


@pytest.mark.parametrize("cls", [SpeedMPC, SpeedLinearMPC])
@pytest.mark.parametrize("alpha, n", [(0.5, 14), (1.5, 5), (1.0, 7)])
def test_adaptive_horizon_keeps_the_span(paper_scenario, paper_trajectory, cls, alpha, n):
    # Remark 8.8 (well-posed reading): n = min{n : Σ α_s dt >= N_p dt}, from the last α
    sc = _scenario(paper_scenario, alpha_bounds=(alpha, alpha), adaptive_horizon=True,
                   **_UNIFORM_7)
    horizons = list(_horizons(cls, sc, paper_trajectory))
    assert horizons[-1] == n and set(horizons) <= {7, n}


def _horizons(cls, sc, traj):
    """Horizon of the first four steps from the reference start (no wind)."""
    ctrl = cls(traj, sc.limits, on_3dof(sc.controller))
    plant = _plant(sc)
    x0, u0 = traj.state_input(traj.t0)
    plant.reset(np.array([x0[0, 0], x0[0, 1], traj.altitude]), x0[0, 2], u0[0, 0])
    ctrl.reset(traj.t0, plant.output(), u0[0])
    for k in range(4):
        u = ctrl.step(traj.t0 + k * sc.controller.Te, plant.output())
        yield ctrl.info.horizon
        plant.step(u, sc.controller.Te)


def test_adaptive_horizon_is_off_by_default_and_for_path(paper_scenario, paper_trajectory):
    sc = _scenario(paper_scenario, alpha_bounds=(0.5, 0.5))
    n = sc.controller.horizon
    assert set(_horizons(SpeedLinearMPC, sc, paper_trajectory)) == {n}
    sc = _scenario(paper_scenario, adaptive_horizon=True)
    assert set(_horizons(PathMPC, sc, paper_trajectory)) == {n}


# --------------------------------------------------------------------------- far start
def test_far_start_joins_at_the_closest_point_and_caps_the_error(paper_scenario,
                                                                  paper_trajectory):
    sc = _scenario(paper_scenario, "5@90")
    ctrl = PathMPC(paper_trajectory, sc.limits, on_3dof(sc.controller))
    res, _ = fly(ctrl, sc, paper_trajectory, t_end=20.0, start=FAR_START)
    # the first search is global: the closest point of the whole reference
    ts = np.linspace(paper_trajectory.t0, paper_trajectory.tf, 200_001)
    d = np.hypot(*(paper_trajectory.flat(ts) - FAR_START[:2]).T)
    assert res.tau[0] == pytest.approx(ts[np.argmin(d)], abs=2e-3)
    assert res.extras["path_distance_m"][0] == pytest.approx(d.min(), abs=1e-3)
    # the QP sees the vehicle at the capture offset from its reference point, no farther
    sol = ctrl.last_solution
    x_ref, _ = ctrl.last_reference
    d_last = res.extras["path_distance_m"][-1]
    seen = np.hypot(*(sol.x[0, :2] - x_ref[0, :2]))
    assert seen == pytest.approx(ctrl.clock.capture_offset(d_last))
    p = ctrl.path
    assert p.capture_distance <= seen <= p.capture_max < d_last
    assert ctrl.clock.capture_offset(10.0) == 10.0 and ctrl.clock.capture_offset(1e4) == p.capture_max
    # τ does not race along the path while far away; the distance decreases
    dist = res.extras["path_distance_m"]
    assert np.diff(res.tau).max() <= ctrl.path.max_advance * sc.controller.Te + TOL_TAU
    assert dist[-1] < dist[0] - 100.0
    assert res.tau[-1] - res.tau[0] < res.t[-1] - res.t[0]


# --------------------------------------------------------------------------- closed loop
@pytest.mark.parametrize("wind", WINDS)
def test_path_modes_follow_at_least_as_well_as_l1(paper_scenario, paper_trajectory, wind):
    sc = _scenario(paper_scenario, wind)
    traj = paper_trajectory
    metrics = {}
    for mode in ("l1", "path", "speed", "speed-linear"):
        res, m = fly(make_controller(mode, sc, traj), sc, traj, t_end=SHORT_S)
        assert res.end == "time limit", mode
        assert m.input_violation_max == 0.0 and m.rate_violation_max == 0.0, mode
        metrics[mode] = m
        if mode != "l1":
            miss = _misses_in_window(res, traj)
            assert miss.size >= 1 and miss.max() <= WAYPOINT_MISS_M, (mode, miss)
            assert m.solver_failures == 0, mode
    for mode in ("path", "speed", "speed-linear"):
        assert metrics[mode].path_error_rms_m <= metrics["l1"].path_error_rms_m, (
            mode, metrics[mode].path_error_rms_m, metrics["l1"].path_error_rms_m)


def test_tracking_keeps_the_limits_under_wind(paper_scenario, paper_trajectory):
    sc = _scenario(paper_scenario, "5@90")
    _, m = fly(make_controller("tracking", sc, paper_trajectory), sc, paper_trajectory,
               t_end=SHORT_S)
    assert m.input_violation_max == 0.0 and m.rate_violation_max == 0.0


@pytest.mark.slow
def test_paper_flight_path_beats_tracking_and_the_far_start_converges(paper_scenario,
                                                                       paper_trajectory):
    traj = paper_trajectory
    sc = _scenario(paper_scenario, "5@90")
    _, m_track = fly(make_controller("tracking", sc, traj), sc, traj)
    res, m_path = fly(make_controller("path", sc, traj), sc, traj)
    assert m_track.completed and m_path.completed
    assert m_path.path_error_rms_m < m_track.path_error_rms_m
    assert m_path.max_waypoint_miss_m <= WAYPOINT_MISS_M
    # and the whole flight beats the L1 baseline under the same wind
    _, m_l1 = fly(make_controller("l1", sc, traj), sc, traj)
    assert m_path.path_error_rms_m < m_l1.path_error_rms_m
    # Fig. 8.9: from (−30, −800, 150) the vehicle joins the path and flies the waypoints
    # after the joining point in order
    res, m = fly(make_controller("path", sc, traj), sc, traj, start=FAR_START)
    assert m.completed and m.input_violation_max == 0.0 and m.rate_violation_max == 0.0
    d = path_distance(traj, res.y[:, :2])
    far = np.flatnonzero(d > WAYPOINT_MISS_M)
    k_join = int(far[-1]) + 1                            # within 2 m from here on
    assert k_join < res.steps and res.t[k_join] < 60.0
    wt = np.asarray(traj.waypoint_times)[1:]
    wp = np.asarray(traj.waypoints)[1:, :2]
    ahead = wt > res.tau[k_join]
    assert ahead.sum() >= 3
    miss = polyline_distance(wp[ahead], res.y[k_join:, :2])
    assert miss.max() <= WAYPOINT_MISS_M
    k_pass = [int(np.argmin(np.hypot(*(res.y[:, :2] - w).T))) for w in wp[ahead]]
    assert np.all(np.diff(k_pass) > 0)                   # in order
    # the waypoints before the join are not flown: completed, and says so
    assert m.waypoints_skipped == int(np.sum(np.asarray(m.waypoint_miss_m) > 50.0)) >= 2


def test_osqp_max_iter_bounds_every_qp_and_names_its_field(paper_scenario, paper_trajectory):
    """``controller.osqp_max_iter`` is OSQP's iteration limit for every QP of the
    controller: at 1 the steps stop at the limit (status ``MAX_ITER``, last iterate
    applied) where the default's converge, and still fly commands within the limits; 0 is
    refused."""
    from flatmpc.control.base import SolverStatus

    with pytest.raises(ScenarioError, match="osqp_max_iter: expected an integer >= 1, got 0"):
        dataclasses.replace(paper_scenario.controller, osqp_max_iter=0)
    runs = {}
    for limit in (150, 1):
        sc = _scenario(paper_scenario, "5@90", osqp_max_iter=limit, qp_solver="osqp")
        ctrl = PathMPC(paper_trajectory, sc.limits, on_3dof(sc.controller))
        res, m = fly(ctrl, sc, paper_trajectory, t_end=3.0)
        assert all(h.mpc._settings["max_iter"] == limit for h in ctrl.horizons.values())
        assert np.isfinite(res.u).all() and m.input_violation_max == 0.0
        runs[limit] = (res, ctrl.last_solution)
    res1, last1 = runs[1]
    assert last1.iterations <= 1
    assert np.mean(res1.status == SolverStatus.MAX_ITER) > 0.5
    assert np.mean(runs[150][0].status == SolverStatus.MAX_ITER) < 0.1
