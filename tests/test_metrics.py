"""Metrics on hand-made tiny flights whose answers are known."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import make_interp_spline

from flatmpc.control.base import SolverStatus
from flatmpc.settings.limits import Limits
from flatmpc.sim.metrics import COMPLETION_RADIUS_M, compute_metrics, path_distance, polyline_distance
from flatmpc.sim.loop import SimResult
from flatmpc.planning.trajectory import Trajectory

EXACT = 1e-9
PATH_TOL = 1e-6    # path_distance against an analytic distance


def line_reference(v: float = 20.0, duration: float = 10.0) -> Trajectory:
    """Straight flight north along x at ``v`` for ``duration`` seconds."""
    t = np.linspace(0.0, duration, 11)
    z = np.column_stack([v * t, np.zeros_like(t)])
    bc = ([(1, [v, 0.0]), (2, [0.0, 0.0])], [(1, [v, 0.0]), (2, [0.0, 0.0])])
    return Trajectory(make_interp_spline(t, z, k=5, bc_type=bc), altitude=100.0)


def circle_reference(r: float = 200.0, v: float = 20.0, turns: float = 0.75) -> Trajectory:
    T = turns * 2 * np.pi * r / v
    t = np.linspace(0.0, T, 200)
    om = v / r
    z = r * np.column_stack([np.sin(om * t), 1 - np.cos(om * t)])

    def d(k, tt):
        return r * om**k * np.array([np.sin(om * tt + k * np.pi / 2), -np.cos(om * tt + k * np.pi / 2)])

    bc = ([(1, d(1, 0.0)), (2, d(2, 0.0))], [(1, d(1, T)), (2, d(2, T))])
    return Trajectory(make_interp_spline(t, z, k=5, bc_type=bc), altitude=100.0)


def flight(traj: Trajectory, offset: float = 3.0, Te: float = 0.1, end: str = "end of reference",
           u: np.ndarray | None = None, solve_s: np.ndarray | None = None,
           status: np.ndarray | None = None) -> SimResult:
    """The reference flown exactly in time with a constant lateral (east) offset."""
    t = np.arange(traj.t0, traj.tf + 1e-9, Te)
    n = t.size
    xr, ur = traj.state_input(t)
    y = np.column_stack([xr[:, 0], xr[:, 1] + offset, xr[:, 2], np.full(n, traj.altitude), ur])
    return SimResult(t, y, ur.copy() if u is None else u, xr, ur, t.copy(), np.full(n, np.nan),
                     np.ones(n), np.zeros(n, int), np.full(n, 1e-4) if solve_s is None else solve_s,
                     np.zeros(n, int) if status is None else status, Te, end, 1.5)


def test_constant_offset_along_a_straight_line():
    traj = line_reference()
    m = compute_metrics(flight(traj, 3.0), traj, Limits())
    assert m.path_error_rms_m == pytest.approx(3.0, abs=PATH_TOL)
    assert m.path_error_max_m == pytest.approx(3.0, abs=PATH_TOL)
    assert m.tracking_error_rms_m == pytest.approx(3.0, abs=EXACT)
    assert m.waypoint_miss_m == [pytest.approx(3.0, abs=EXACT)]      # the end point
    assert m.max_waypoint_miss_m == pytest.approx(3.0, abs=EXACT)
    assert m.completed
    assert m.input_violation_max == 0.0 and m.rate_violation_max == 0.0
    assert m.steps == 101 and m.flight_time_s == pytest.approx(10.0)
    assert m.wall_s == 1.5


def test_completion_needs_the_end_and_the_last_waypoint():
    traj = line_reference()
    assert not compute_metrics(flight(traj, 0.0, end="time limit"), traj, Limits()).completed
    assert not compute_metrics(flight(traj, 0.0, end="stall: airspeed 9 m/s"), traj, Limits()).completed
    assert compute_metrics(flight(traj, COMPLETION_RADIUS_M - 1), traj, Limits()).completed
    assert not compute_metrics(flight(traj, COMPLETION_RADIUS_M + 1), traj, Limits()).completed


def test_input_and_rate_violations_in_their_units():
    traj = line_reference()
    base = flight(traj, 0.0)
    u = base.u.copy()
    u[:, 1] = 0.0
    u[40, 0] = 25.5                      # 0.5 m/s above the box
    u[60:, 1] = 0.01                     # one bank step of 0.01 rad in Te = 0.1 s: 0.1 rad/s
    m = compute_metrics(flight(traj, 0.0, u=u), traj, Limits())
    assert m.input_violation_max == pytest.approx(0.5, abs=EXACT)
    # airspeed step 20 → 25.5 in 0.1 s: 55 m/s² vs 0.2 allowed; the largest of both rates
    assert m.rate_violation_max == pytest.approx(55.0 - 0.2, abs=1e-6)
    u[40, 0] = u[39, 0]
    m = compute_metrics(flight(traj, 0.0, u=u), traj, Limits())
    assert m.input_violation_max == 0.0
    assert m.rate_violation_max == pytest.approx(0.1 - 0.04, abs=1e-9)
    # rounding of a difference at exactly the limit is not a violation
    u[:, 1] = 0.3 + 0.004 * np.arange(len(u))
    assert compute_metrics(flight(traj, 0.0, u=u), traj, Limits()).rate_violation_max == 0.0


def test_bank_rate_saturation_counts_the_steps_at_the_rate_limit():
    traj = line_reference()
    u = flight(traj, 0.0).u.copy()                   # 101 steps of Te = 0.1 s
    u[:, 1] = 0.0
    step = Limits().bank_rate * 0.1                  # the largest bank step allowed
    u[11:31, 1] = step * np.arange(1, 21)            # 20 steps of a full-rate ramp
    u[31:41, 1] = u[30, 1] - 0.97 * step * np.arange(1, 11)   # 10 steps below 98 %
    u[41:, 1] = u[40, 1]
    m = compute_metrics(flight(traj, 0.0, u=u), traj, Limits())
    assert m.bank_rate_saturation == pytest.approx(20 / 100)
    assert m.rate_violation_max == 0.0
    assert compute_metrics(flight(traj, 0.0), traj, Limits()).bank_rate_saturation == 0.0


def test_solve_time_statistics_and_failures():
    traj = line_reference()
    n = flight(traj).steps
    solve = np.linspace(0.0, 1e-3, n)               # 0 .. 1 ms
    status = np.zeros(n, int)
    status[[3, 5]] = SolverStatus.FALLBACK_SHIFT
    status[7] = SolverStatus.FALLBACK_REF
    status[9] = SolverStatus.INACCURATE             # not a failure
    m = compute_metrics(flight(traj, solve_s=solve, status=status), traj, Limits())
    assert m.solve_ms_median == pytest.approx(0.5)
    assert m.solve_ms_p99 == pytest.approx(0.99)
    assert m.solver_failures == 3


def test_path_distance_on_a_circle_is_the_radial_distance():
    r = 200.0
    traj = circle_reference(r)
    rng = np.random.default_rng(0)
    ang = rng.uniform(0.1, 1.4 * np.pi, 300)         # within the flown 3/4 turn
    rad = r + rng.uniform(-30, 30, 300)
    p = np.column_stack([rad * np.sin(ang), r - rad * np.cos(ang)])
    np.testing.assert_allclose(path_distance(traj, p), np.abs(rad - r), atol=1e-3)
    # beyond the end, the distance is to the end point
    end = traj.flat(traj.tf)[0]
    assert path_distance(traj, end + [0.0, 0.0])[0] == pytest.approx(0.0, abs=PATH_TOL)


def test_path_error_counts_only_the_lateral_offset_past_the_end():
    """The last step is recorded once the virtual time reaches tf, up to a step past the
    end point: its overshoot along the path is not a path error; its lateral offset is."""
    traj = line_reference()                     # ends at (200, 0), heading north
    res = flight(traj, 0.0)
    res.y[-1, :2] = [200.4, 0.02]               # 0.4 m past the end, 2 cm to the east
    m = compute_metrics(res, traj, Limits())
    assert m.path_error_max_m == pytest.approx(0.02, abs=PATH_TOL)
    p = np.array([[200.4, 0.02], [-3.0, 0.0]])
    np.testing.assert_allclose(path_distance(traj, p), [np.hypot(0.4, 0.02), 3.0], atol=PATH_TOL)
    # only the end is extended: a point before the start keeps its distance to z(t0)
    np.testing.assert_allclose(path_distance(traj, p, extend_end=True), [0.02, 3.0], atol=PATH_TOL)


def test_path_distance_where_the_path_crosses_itself():
    """A point on one pass, next to a crossing, is not charged the distance to the other pass."""
    t = np.linspace(0, 2 * np.pi, 120)
    z = 300 * np.column_stack([np.sin(t), np.sin(t) * np.cos(t)])   # a figure eight
    zd = lambda tt: 300 * np.array([np.cos(tt), np.cos(2 * tt)])
    zdd = lambda tt: 300 * np.array([-np.sin(tt), -2 * np.sin(2 * tt)])
    spl = make_interp_spline(t * 10, z, k=5, bc_type=([(1, zd(0) / 10), (2, zdd(0) / 100)],
                                                      [(1, zd(2 * np.pi) / 10), (2, zdd(2 * np.pi) / 100)]))
    traj = Trajectory(spl)
    tq = traj.t0 + np.linspace(0.0, traj.duration, 5001)
    pts = traj.flat(tq)
    assert path_distance(traj, pts).max() < 1e-4


def test_polyline_distance_is_exact():
    line = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    pts = np.array([[5.0, 2.0], [12.0, 5.0], [-3.0, -4.0], [10.0, 10.0]])
    np.testing.assert_allclose(polyline_distance(pts, line), [2.0, 2.0, 5.0, 0.0], atol=EXACT)


def test_altitude_error_on_the_6dof_plant(paper_scenario, paper_trajectory):
    """The 6-DOF plant holds the waypoints' altitude: a short flight, the metric is measured."""
    import dataclasses

    from flatmpc.sim.runner import run_case

    sc = paper_scenario.with_(simulation=dataclasses.replace(paper_scenario.simulation, plant="6dof",
                                                             margin_s=0.0))
    from flatmpc.planning.planner import plan
    from flatmpc.settings.scenario import Mission

    m = Mission(np.array([0.0, 0.0, 150.0]), np.array([[400.0, 100.0, 150.0]]))
    traj = plan(m, sc.limits, sc.planner).trajectory
    res, met = run_case(sc.with_(mission=m), traj, "tracking")
    assert 0.0 < met.altitude_error_max_m < 5.0
    assert met.altitude_error_max_m == pytest.approx(np.max(np.abs(res.y[:, 3] - 150.0)))
