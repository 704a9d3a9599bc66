"""Trajectory generation: waypoints, limits (verified), physics, typed failures."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from flatmpc.planning import shapes
from flatmpc.errors import DetourWarning, InfeasibleTrajectoryError, ScenarioError
from flatmpc.settings.limits import Limits
from flatmpc.models.uav3dof import UAV3DOF
from flatmpc.planning.planner import plan, verify
from flatmpc.settings.scenario import Mission, PlannerSettings

WAYPOINT_TOL = 1e-6   # m


def test_paper_trajectory_passes_every_waypoint_and_meets_every_limit(paper_plan, paper_scenario):
    tr, rep = paper_plan.trajectory, paper_plan.report
    assert rep.ok and rep.max_violation == 0.0
    pts = np.vstack([paper_scenario.mission.start[:2], paper_scenario.mission.waypoints[:, :2]])
    np.testing.assert_allclose(tr.flat(tr.waypoint_times), pts, atol=WAYPOINT_TOL)
    lim = paper_scenario.limits
    assert lim.airspeed_min <= rep.airspeed_min and rep.airspeed_max <= lim.airspeed_max
    assert rep.bank_max_abs <= lim.bank and rep.bank_rate_max_abs <= lim.bank_rate
    assert rep.airspeed_rate_max_abs <= lim.airspeed_rate
    # the verification grid is at least 10x the collocation grid (6 points per knot span)
    n_spans = np.unique(tr.spline.t[tr.degree:-tr.degree]).size - 1
    assert rep.grid_points >= 10 * 6 * n_spans
    # an independent, even finer check
    fine = verify(tr, lim, points_per_span=400)
    assert fine.ok
    assert tr.altitude == 150.0


def test_verify_finds_a_peak_between_its_grid_points(paper_trajectory):
    """The report is the trajectory's extreme, not the grid's: a coarse grid, each local
    maximum refined, gives the finest grid's maxima (the unrefined coarse grid misses them)."""
    tr = paper_trajectory
    fine = verify(tr, Limits(), points_per_span=2000)
    # limits 1 % above the extremes, so that the tight one below is the only violation
    lim = Limits(airspeed_min=0.99 * fine.airspeed_min, airspeed_max=1.01 * fine.airspeed_max,
                 bank=1.01 * fine.bank_max_abs, airspeed_rate=1.01 * fine.airspeed_rate_max_abs,
                 bank_rate=1.01 * fine.bank_rate_max_abs)
    coarse = verify(tr, lim, points_per_span=3)
    for f in ("airspeed_max", "bank_max_abs", "airspeed_rate_max_abs", "bank_rate_max_abs"):
        assert getattr(coarse, f) == pytest.approx(getattr(fine, f), rel=1e-7), f
    assert coarse.airspeed_min == pytest.approx(fine.airspeed_min, rel=1e-7)
    # the coarse grid alone is off by far more than that
    k = tr.degree
    spans = np.unique(tr.spline.t[k:-k])
    tt = np.concatenate([np.linspace(a, b, 4) for a, b in zip(spans[:-1], spans[1:])])
    grid_rate = np.abs(tr.input_rate(tt)[:, 1]).max()
    assert fine.bank_rate_max_abs - grid_rate > 1e-5 * fine.bank_rate_max_abs
    # and a limit just under the true peak is reported violated, at the peak's time
    tight = dataclasses.replace(lim, bank_rate=fine.bank_rate_max_abs * (1 - 1e-6))
    rep = verify(tr, tight, points_per_span=3)
    assert not rep.ok and rep.excess["bank_rate"] > 0
    assert abs(np.abs(tr.input_rate(rep.worst_time["bank_rate"])[0, 1]) - fine.bank_rate_max_abs) < 1e-9


def test_start_heading_and_steady_start(paper_trajectory):
    tr = paper_trajectory
    x0, u0 = tr.state_input(tr.t0)
    np.testing.assert_allclose(x0[0, :2], [0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(x0[0, 2], math.atan2(200, 500), atol=1e-9)   # toward waypoint 0
    np.testing.assert_allclose(u0[0, 1], 0.0, atol=1e-9)                    # wings level
    np.testing.assert_allclose(tr.input_rate(tr.t0)[0], 0.0, atol=1e-9)


def test_open_loop_simulation_of_planned_inputs_reproduces_planned_states(paper_trajectory):
    """Physics check: integrate (8.35) with u_ref(t) and compare with x_ref(t)."""
    tr = paper_trajectory
    sys = UAV3DOF()

    def rhs(t, x):
        return sys.dynamics(x, tr.input(t)[0])

    t_eval = np.linspace(tr.t0, tr.tf, 400)
    sol = solve_ivp(rhs, (tr.t0, tr.tf), tr.state(tr.t0)[0], t_eval=t_eval, rtol=1e-10, atol=1e-8,
                    method="DOP853")
    err = np.hypot(*(sol.y[:2].T - tr.state(t_eval)[:, :2]).T)
    assert err.max() < 0.05, err.max()        # metres, after ~3.5 km of flight
    np.testing.assert_allclose(sol.y[2], tr.state(t_eval)[:, 2], atol=1e-4)


def test_three_d_waypoints_keep_the_start_altitude():
    m = Mission(np.array([0.0, 0.0, 80.0]), np.array([[400.0, 0.0], [800.0, 300.0]]))
    assert np.all(m.waypoints[:, 2] == 80.0)
    p = plan(m)
    assert p.report.ok and p.trajectory.altitude == 80.0


def test_given_start_heading_and_airspeed_are_met():
    m = Mission(np.array([0.0, 0.0, 100.0]), np.array([[500.0, 300.0], [900.0, 0.0]]),
                start_heading=0.3, start_airspeed=20.0)
    p = plan(m)
    x0, u0 = p.trajectory.state_input(0.0)
    np.testing.assert_allclose([x0[0, 2], u0[0, 0]], [0.3, 20.0], atol=1e-8)
    assert p.report.ok


def test_smoothness_objective_keeps_the_cruise_speed():
    m = Mission(np.array([0.0, 0.0, 100.0]), np.array([[500.0, 300.0], [900.0, 0.0]]))
    p = plan(m, Limits(), PlannerSettings(objective="smoothness", cruise_speed=20.0))
    assert p.report.ok and abs(p.cruise_speed - 20.0) < 1e-12
    assert 19.0 < p.report.airspeed_min and p.report.airspeed_max < 21.0


def test_duration_objective_is_faster_than_smoothness():
    m = Mission(np.array([0.0, 0.0, 100.0]), np.array([[500.0, 300.0], [900.0, 0.0]]))
    fast = plan(m)
    slow = plan(m, Limits(), PlannerSettings(objective="smoothness"))
    assert fast.trajectory.duration < slow.trajectory.duration


# ------------------------------------------------------------------ property tests
@st.composite
def feasible_missions(draw):
    """Random walks of waypoints 350-700 m apart turning at most 100° each."""
    n = draw(st.integers(1, 5))
    heading = draw(st.floats(-math.pi, math.pi))
    pts = [np.zeros(2)]
    psi = heading
    for i in range(n):
        if i:
            psi += draw(st.floats(-1.75, 1.75))
        d = draw(st.floats(350.0, 700.0))
        pts.append(pts[-1] + d * np.array([math.cos(psi), math.sin(psi)]))
    pts = np.array(pts)
    return Mission(np.array([0.0, 0.0, 120.0]), pts[1:])


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(feasible_missions())
def test_random_feasible_missions_verify(mission):
    p = plan(mission)
    assert p.report.ok
    pts = np.vstack([mission.start[:2], mission.waypoints[:, :2]])
    np.testing.assert_allclose(p.trajectory.flat(p.trajectory.waypoint_times), pts, atol=WAYPOINT_TOL)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.floats(-300, 300), st.floats(-300, 300)), min_size=1, max_size=5))
# found by this test in CI: the airspeed rate peaked 2.7e-6 m/s^2 over its limit between two
# points of the planner's verification grid, so the plan was accepted (verify now refines)
@example(wps=[(0.0, 160.49956441899155), (0.0, 0.2), (85.2532421876981, -228.3125)])
def test_any_mission_verifies_or_fails_typed(wps):
    """Never a silently violating trajectory: a verified plan, or a typed error."""
    m = Mission(np.array([0.0, 0.0, 100.0]), np.array(wps))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DetourWarning)
            p = plan(m)
    except (InfeasibleTrajectoryError, ScenarioError) as e:
        assert str(e)
        return
    assert p.report.ok
    assert verify(p.trajectory, Limits(), points_per_span=200).ok


# ------------------------------------------------------------------ failures
def test_waypoints_too_close_for_the_turn_radius_are_infeasible():
    # a hairpin: 60 m out and back, far tighter than the ~100 m turn radius at 0.43 rad bank
    m = Mission(np.array([0.0, 0.0, 100.0]), np.array([[60.0, 0.0], [60.0, 40.0], [0.0, 40.0]]))
    with pytest.raises(InfeasibleTrajectoryError) as ei:
        plan(m, settings=PlannerSettings(detours=False))
    e = ei.value
    assert e.constraint in ("airspeed_min", "airspeed_max", "bank", "airspeed_rate", "bank_rate")
    assert e.excess > 0 and e.waypoint is not None
    assert e.constraint in str(e) and "exceeds it by" in str(e)


def test_duplicate_consecutive_waypoints_are_rejected():
    with pytest.raises(ScenarioError, match=r"waypoints\[1\].*duplicate"):
        plan(Mission(np.array([0.0, 0.0, 100.0]), np.array([[500.0, 0.0], [500.0, 0.0]])))
    with pytest.raises(ScenarioError, match="duplicate of mission.start"):
        plan(Mission(np.array([0.0, 0.0, 100.0]), np.array([[0.0, 0.0], [500.0, 0.0]])))


def test_nan_and_empty_waypoints_are_rejected():
    with pytest.raises(ScenarioError, match=r"waypoints\[0\]\[1\]"):
        Mission(np.array([0.0, 0.0, 100.0]), np.array([[500.0, np.nan]]))
    with pytest.raises(ScenarioError, match="at least one waypoint"):
        Mission(np.array([0.0, 0.0, 100.0]), np.zeros((0, 3)))


def test_start_airspeed_outside_limits_is_rejected():
    m = Mission(np.array([0.0, 0.0, 100.0]), np.array([[500.0, 0.0]]), start_airspeed=30.0)
    with pytest.raises(ScenarioError, match="start_airspeed"):
        plan(m)


def test_replanning_from_a_reference_point_in_a_turn_is_continuous(paper_trajectory, paper_scenario):
    """A new plan started from the flags of the current reference keeps position, heading,
    airspeed, bank and their rates continuous across the switch."""
    old = paper_trajectory
    lim = paper_scenario.limits
    tau = 28.8      # in the first turn, bank near its largest value
    assert abs(old.input(tau)[0, 1]) > 0.2
    fl = old.flags(tau, 3)[:, 0]
    m = Mission(np.append(fl[0], 150.0), np.array([[-200.0, 300.0], [300.0, 300.0]]))
    new = plan(m, lim, start_flags=fl[1:]).trajectory
    np.testing.assert_allclose(new.flat(new.t0), old.flat(tau), atol=1e-9)
    np.testing.assert_allclose(new.state(new.t0)[0, 2] % (2 * np.pi),
                               old.state(tau)[0, 2] % (2 * np.pi), atol=1e-9)
    np.testing.assert_allclose(new.input(new.t0), old.input(tau), atol=1e-9)
    np.testing.assert_allclose(new.input_rate(new.t0), old.input_rate(tau), atol=1e-9)
    assert verify(new, lim).ok


def test_bad_start_flags_are_rejected():
    m = Mission(np.array([0.0, 0.0, 100.0]), np.array([[500.0, 0.0]]))
    with pytest.raises(ScenarioError, match="start_flags"):
        plan(m, start_flags=np.zeros((2, 2)))
    with pytest.raises(ScenarioError, match="start speed"):
        plan(m, start_flags=np.array([[5.0, 0.0], [0.0, 0.0], [0.0, 0.0]]))


# ------------------------------------------------------------------ robustness (issue 14)
@pytest.mark.parametrize("name, mission", [
    ("s-turns 110° / 350 m", shapes.s_turns(3, 110.0, 350.0)),
    ("s-turns 95° / 500 m", shapes.s_turns(3, 95.0, 500.0)),
    ("lawnmower 200 m", shapes.lawnmower(6, 1000.0, 200.0)),
    ("figure-eight 300 m", shapes.figure_eight(300.0)),
    ("walk ±170°", shapes.random_walk(8, 215, (600, 1000), 170)),
    ("walk ±120°, seed 209", shapes.random_walk(8, 209, (400, 700), 120)),
    ("walk ±120°, seed 5", shapes.random_walk(8, 5, (400, 700), 120)),
])
def test_flyable_mission_families_plan(name, mission):
    """Families the old planner called infeasible (S-turns, seeded walks it failed on)
    and survey shapes: each plans, verified, through every waypoint."""
    p = plan(mission)
    assert p.report.ok, name
    pts = np.vstack([mission.start[:2], mission.waypoints[:, :2]])
    np.testing.assert_allclose(p.trajectory.flat(p.trajectory.waypoint_times), pts, atol=WAYPOINT_TOL)


def test_waypoint_times_are_free_not_proportional_to_chords():
    """Each segment's duration is chosen by the optimisation: on an S-turn mission the
    segment speeds (chord / duration) differ from one another by more than 2 %."""
    m = shapes.s_turns(2, 110.0, 350.0)
    p = plan(m)
    pts = np.vstack([m.start[:2], m.waypoints[:, :2]])
    speed = np.hypot(*np.diff(pts, axis=0).T) / np.diff(p.trajectory.waypoint_times)
    assert np.ptp(speed) / speed.mean() > 0.02


def test_infeasible_message_names_the_short_leg():
    m = Mission(np.array([0.0, 0.0, 100.0]), np.array([[60.0, 0.0], [60.0, 40.0], [0.0, 40.0]]))
    with pytest.raises(InfeasibleTrajectoryError, match=r"are 40 m apart, less than the \d+ m diameter"):
        plan(m, settings=PlannerSettings(detours=False))


@st.composite
def loosened(draw):
    """A base limit set near the chapter's and a looser one (each limit relaxed by 0-60 %)."""
    base = Limits(airspeed_min=draw(st.floats(17.0, 19.0)), airspeed_max=draw(st.floats(23.0, 26.0)),
                  bank=draw(st.floats(0.35, 0.5)), airspeed_rate=draw(st.floats(0.15, 0.3)),
                  bank_rate=draw(st.floats(0.03, 0.06)))
    f = [draw(st.floats(1.0, 1.6)) for _ in range(5)]
    loose = Limits(airspeed_min=base.airspeed_min / f[0], airspeed_max=base.airspeed_max * f[1],
                   bank=min(base.bank * f[2], 1.2), airspeed_rate=base.airspeed_rate * f[3],
                   bank_rate=base.bank_rate * f[4])
    return base, loose


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(feasible_missions(), loosened())
def test_loosening_a_limit_never_breaks_a_planned_mission(mission, limits):
    base, loose = limits
    try:
        plan(mission, base)
    except InfeasibleTrajectoryError:
        return
    assert plan(mission, loose).report.ok


def test_the_sparse_planner_plans_what_the_dense_one_plans(monkeypatch):
    """Above ``_DENSE_MAX`` unknowns the planner's matrices are sparse (memory linear in the
    mission's size). Forced either way on one survey, both verify and agree."""
    from flatmpc.planning import planner as P

    mission = shapes.lawnmower(lanes=6)
    monkeypatch.setattr(P, "_DENSE_MAX", 10**9)
    dense = plan(mission)
    monkeypatch.setattr(P, "_DENSE_MAX", 0)
    sparse = plan(mission)
    assert dense.report.ok and sparse.report.ok
    assert sparse.trajectory.tf == pytest.approx(dense.trajectory.tf, rel=1e-9)
    t = np.linspace(dense.trajectory.t0, dense.trajectory.tf, 500)
    np.testing.assert_allclose(sparse.trajectory.flat(t)[0], dense.trajectory.flat(t)[0], atol=1e-5)


@pytest.mark.slow
def test_a_thousand_waypoints_plan_in_bounded_memory():
    """A 1000-waypoint mission (a 27 km random walk) plans and verifies; its peak memory
    stays far below a dense problem's (the dense derivative bases alone would be ~2 GB)."""
    import tracemalloc

    tracemalloc.start()
    try:
        p = plan(shapes.random_walk(1000))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert p.report.ok
    assert peak < 600e6
