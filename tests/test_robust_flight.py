"""Off-nominal flight: starts off the reference, a gusty 6-DOF flight that used to fall into
a limit cycle at the bank-rate limit, and the tracking clock re-timed by (8.20).

Each test failed on the controller of 2026-12-14 (3.5 s horizon, 2 s wind filter, starts
pointed at the reference's start, tracking never re-timed); the numbers in the docstrings
are what that controller and this one measured.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flatmpc.cli import join_negative_values
from flatmpc.commands.simulate import parse_start
from flatmpc.errors import ScenarioError
from flatmpc.sim.runner import run_case
from flatmpc.settings.wind import Wind, parse_wind

#: Largest waypoint miss after the capture on the 3-DOF plant (issue 13) [m].
CAPTURE_MISS_M = 2.0


def _with_sim(sc, **sim):
    if "wind" in sim:
        sim["wind"] = parse_wind(sim["wind"])
    return sc.with_(simulation=dataclasses.replace(sc.simulation, **sim))


def _with_controller(sc, **fields):
    return sc.with_(controller=dataclasses.replace(sc.controller, **fields))


def _assert_rms_below(m, factor, ref):
    """``m``'s path error rms is below ``factor`` times ``ref``'s (both in the message)."""
    assert m.path_error_rms_m < factor * ref.path_error_rms_m, (m.path_error_rms_m,
                                                                 ref.path_error_rms_m)


def _path_beats_l1(sc, trajectory, factor):
    """Fly ``sc`` in ``path`` and in L1: ``path`` completes below ``factor`` times L1's
    path error rms, with no command outside its box or rate limit. Returns its metrics."""
    _, m = run_case(sc, trajectory, "path")
    _, m_l1 = run_case(sc, trajectory, "l1")
    assert m.completed
    _assert_rms_below(m, factor, m_l1)
    assert m.input_violation_max == 0.0 and m.rate_violation_max == 0.0
    return m


def test_start_two_metres_off_flies_along_the_path(paper_scenario, paper_trajectory):
    """From (1, 2) tracking used to point back at the reference start, turn around and
    miss the waypoints by 537 m (not completed); the default heading is now the path's at
    its closest point."""
    res, m = run_case(paper_scenario, paper_trajectory, "tracking", np.array([1.0, 2.0, 150.0]))
    assert m.completed
    assert m.max_waypoint_miss_m < CAPTURE_MISS_M
    psi0 = float(res.y[0, 2])
    psi_ref = float(paper_trajectory.state(np.array([paper_trajectory.t0]))[0, 2])
    assert abs(math.remainder(psi0 - psi_ref, 2 * math.pi)) < 0.05


@pytest.mark.slow
def test_tracking_retimes_from_a_start_facing_away(paper_scenario, paper_trajectory):
    """60 m off the path, heading opposite to it: tracking's clock runs on while the
    vehicle turns around, so it is re-initialised by (8.20) past ``tracking_retime`` and
    counted; every waypoint after the capture is flown within 2 m."""
    t = np.array([20.0])
    z, zd = paper_trajectory.flat(t)[0], paper_trajectory.flat(t, 1)[0]
    n = np.array([-zd[1], zd[0]]) / math.hypot(*zd)
    start = np.array([*(z + 60.0 * n), 150.0])
    heading = math.atan2(-zd[1], -zd[0])
    res, m = run_case(paper_scenario, paper_trajectory, "tracking", start, heading)
    assert m.completed
    assert m.retimings > 0
    # waypoints after the capture: those the reference reaches after the first 60 s
    wt = np.asarray(paper_trajectory.waypoint_times)[1:]
    late = np.asarray(m.waypoint_miss_m)[wt > 60.0]
    assert late.size >= 4 and late.max() < CAPTURE_MISS_M
    # the pure time-based tracking (the chapter's) never re-times
    literal = _with_controller(paper_scenario, tracking_retime=math.inf)
    _, m_lit = run_case(literal, paper_trajectory, "tracking", start, heading)
    assert m_lit.retimings == 0


@pytest.mark.slow
def test_tracking_in_light_turbulence_holds_half_of_l1s_error(paper_scenario, paper_trajectory):
    """6-DOF, calm air, light turbulence, seed 2. Re-timed only past 10 m (the default
    until 2026-12-15), tracking flew 1.64 m rms against L1's 1.93 m, its reference point
    up to 10 m ahead of or behind the vehicle. Re-timed past 2 m (``tracking_retime``) it flies 0.70 m, and its clock still runs on
    the nominal time in almost every step."""
    sc = _with_sim(paper_scenario, plant="6dof", gusts="light", seed=2)
    assert sc.controller.tracking_retime == 2.0
    _, m = run_case(sc, paper_trajectory, "tracking")
    _, m_l1 = run_case(sc, paper_trajectory, "l1")
    assert m.completed
    _assert_rms_below(m, 0.5, m_l1)
    assert 0 < m.retimings < 0.05 * m.steps


@pytest.mark.slow
def test_gusty_6dof_flight_has_no_limit_cycle_at_the_bank_rate_limit(paper_scenario,
                                                                      paper_trajectory):
    """6-DOF, 4 m/s from the east, light turbulence, seed 0: the 3.5 s horizon fell into a
    limit cycle (bank swinging between ±0.43 rad at the ±0.04 rad/s rate limit, heading
    error ±40°, 64 m rms, not completed; L1 2.2 m). Measured now: 3.2 m rms, heading error
    at most 8.6°, the bank at its limit 0.4 % of the flight."""
    sc = _with_sim(paper_scenario, plant="6dof", wind="4@90", gusts="light", seed=0)
    res, m = run_case(sc, paper_trajectory, "path")
    assert m.completed
    assert m.path_error_rms_m < 5.0
    e = np.remainder(res.y[:, 2] - res.extras["x_ref_used"][:, 2] + np.pi, 2 * np.pi) - np.pi
    assert np.degrees(np.abs(e).max()) < 20.0
    at_limit = float(np.mean(np.abs(res.u[:, 1]) > 0.98 * sc.limits.bank))
    assert at_limit < 0.05, at_limit


@pytest.mark.slow
def test_moderate_turbulence_8_mps_path_mode_beats_l1(paper_scenario, paper_trajectory):
    """6-DOF, 8 m/s from the north-east, moderate turbulence, seed 3 (the issue's case):
    path mode was 75 m rms and not completed (a waypoint missed by 129 m) where L1 flew
    30 m rms. Before the gust entered the prediction model it flew 13.8 m (L1 33.5 m); now
    3.7 m."""
    sc = _with_sim(paper_scenario, plant="6dof", wind="8@45", gusts="moderate", seed=3)
    _path_beats_l1(sc, paper_trajectory, 0.25)


@pytest.mark.slow
def test_moderate_turbulence_is_bounded_by_the_bank_rate(paper_scenario):
    """Calm air, moderate turbulence, seed 0. Under the chapter's 0.04 rad/s the bank of
    ``path`` moves at its rate limit in two thirds of the steps (3.86 m rms; L1 4.33 m at
    the limit in 95 %); under 0.1 rad/s, everything else the same, ``path`` flies 0.93 m
    and L1 3.20 m: the MPC meets half of L1's error once it has the roll authority."""
    from flatmpc.planning.planner import plan

    sc = _with_sim(paper_scenario, plant="6dof", gusts="moderate", seed=0)
    sc = sc.with_(limits=dataclasses.replace(sc.limits, bank_rate=0.1))
    traj = plan(sc.mission, sc.limits, sc.planner).trajectory
    _, m = run_case(sc, traj, "path")
    _, m_l1 = run_case(sc, traj, "l1")
    assert m.completed and m_l1.completed
    assert m.path_error_rms_m < 1.5 and m.path_error_rms_m < 0.5 * m_l1.path_error_rms_m
    assert m.bank_rate_saturation < 0.25
    assert m.input_violation_max == 0.0 and m.rate_violation_max == 0.0


def test_6dof_turn_gain_is_identified_and_shrinks_the_calm_floor(paper_scenario, paper_trajectory):
    """The Aerosonde under its autopilot turns at 0.94 of the coordinated-turn rate; the
    runner identifies it (1 for the 3-DOF plant) and the bank map removes the standing
    turn error: calm 6-DOF path error 0.63 m rms with k = 1, 0.24 m with k identified."""
    from flatmpc.control.identify import identify

    sc = _with_sim(paper_scenario, plant="6dof", wind="0@0", gusts="none")
    k6 = identify(sc, paper_trajectory).controller.turn_gain
    k3 = identify(_with_sim(paper_scenario, plant="3dof"), paper_trajectory).controller.turn_gain
    assert 0.9 < k6 < 0.97 and k3 == 1.0
    _, m = run_case(sc, paper_trajectory, "path")
    _, m1 = run_case(_with_controller(sc, turn_gain=1.0), paper_trajectory, "path")
    _assert_rms_below(m, 0.6, m1)
    assert m.rate_violation_max == 0.0 and m.input_violation_max == 0.0


@pytest.mark.slow
def test_response_delay_is_identified_and_led(paper_scenario, paper_trajectory):
    """The Aerosonde's turn answers its bank command 0.2 s late (the roll loop and the
    airframe's yaw response); make_controller identifies it (0 for the 3-DOF plant) and the QP
    plans from the state that far ahead. 6-DOF in calm air, the gust lag left out: 0.120 m
    rms without the lead, 0.064 m with it. In moderate turbulence (4 m/s from the
    north-east, seed 0) with the default lead (turn delay and gust lag) ``path`` stays
    under half of L1's error."""
    from flatmpc.control.identify import identify

    sc = _with_sim(paper_scenario, plant="6dof")
    d6 = identify(sc, paper_trajectory).controller.response_delay_s
    d3 = identify(_with_sim(paper_scenario, plant="3dof"), paper_trajectory).controller
    assert d6 == pytest.approx(0.2) and d3.response_delay_s == 0.0
    turn_only = _with_controller(sc, gust_lag_s=0.0)
    _, m = run_case(turn_only, paper_trajectory, "path")
    _, m0 = run_case(_with_controller(turn_only, response_delay_s=0.0), paper_trajectory, "path")
    assert m.completed
    _assert_rms_below(m, 0.65, m0)
    gusty = _with_sim(paper_scenario, plant="6dof", wind="4@45", gusts="moderate", seed=0)
    _path_beats_l1(gusty, paper_trajectory, 0.5)


@pytest.mark.slow
def test_fast_gust_held_over_the_horizon_holds_calm_moderate_turbulence(paper_scenario,
                                                                        paper_trajectory):
    """The hardest class of the campaign, 6-DOF in calm air with moderate turbulence,
    seed 0: with the gust filter of 0.1 s decaying over 6 s (the defaults before
    2026-12-19) ``path`` flew 3.18 m rms; with the Kalman filter (0.05 s without noise)
    held over 20 s it flies 2.29 m, L1 4.33 m (both with the lead of the turn delay
    alone, the gust lag left out)."""
    sc = _with_controller(_with_sim(paper_scenario, plant="6dof", gusts="moderate", seed=0),
                          gust_lag_s=0.0)
    old = _with_controller(sc, gust_filter_s=0.1, gust_decay_s=6.0)
    _, m = run_case(sc, paper_trajectory, "path")
    _, m_old = run_case(old, paper_trajectory, "path")
    _, m_l1 = run_case(sc, paper_trajectory, "l1")
    assert m.completed
    _assert_rms_below(m, 0.8, m_old)
    _assert_rms_below(m, 0.6, m_l1)


def test_gust_lag_is_identified_on_the_plant():
    """A side-wind step: the Aerosonde weathercocks into it, so the drift the model sees
    answers 0.3 s late (at 23 m/s: 0.31 s); the 3-DOF plant's drift is the model's (0).
    The plant is left in calm air."""
    from flatmpc.sim.fixedwing import FixedWingPlant
    from flatmpc.control.identify import identify_gust_lag
    from flatmpc.sim.plant import UAV3DOFPlant

    p3 = UAV3DOFPlant(wind=Wind(2.0, 1.0))
    assert identify_gust_lag(p3, 23.0) == 0.0
    assert p3.wind == Wind()
    p6 = FixedWingPlant()
    assert 0.25 <= identify_gust_lag(p6, 23.0) <= 0.4
    assert p6.wind == Wind()


@pytest.mark.slow
def test_gust_lag_is_led_in_moderate_turbulence(paper_scenario, paper_trajectory):
    """The calm-air moderate-turbulence flight (6-DOF, seed 1) that held ``path``'s p95
    above L1's in the campaign: 6.12 m rms with the lead of the turn delay alone (0.2 s),
    3.01 m with the gust lag added (0.5 s); L1 flies 3.76 m (measured 2026-12-19)."""
    from flatmpc.control.identify import identify

    sc = _with_sim(paper_scenario, plant="6dof", gusts="moderate", seed=1)
    assert identify(sc, paper_trajectory).controller.gust_lag_s == pytest.approx(0.3)
    m = _path_beats_l1(sc, paper_trajectory, 0.9)
    _, m0 = run_case(_with_controller(sc, gust_lag_s=0.0), paper_trajectory, "path")
    _assert_rms_below(m, 0.6, m0)


def test_measurement_delay_is_part_of_the_identified_lead(paper_scenario, paper_trajectory):
    """A measurement ``delay_steps`` control periods old is led as well: on the 3-DOF plant
    (no turn delay) with a 3-step delay the lead is 0.03 s, and the ``path`` flight's
    error falls from 0.0194 to 0.0086 m rms (measured 2026-12-19)."""
    from flatmpc.control.identify import identify

    sc = _with_sim(paper_scenario, delay_steps=3)
    assert identify(sc, paper_trajectory).controller.response_delay_s == pytest.approx(0.03)
    _, m = run_case(sc, paper_trajectory, "path")
    _, m0 = run_case(_with_controller(sc, response_delay_s=0.0), paper_trajectory, "path")
    assert m.completed and m0.completed
    _assert_rms_below(m, 0.6, m0)


def test_lead_is_the_constant_turn_in_the_current_wind(paper_scenario, paper_trajectory):
    """``MPCController._lead`` against the integrated model: airspeed, bank and wind held."""
    from scipy.integrate import solve_ivp

    from flatmpc.control.modes import make_controller

    sc = _with_controller(paper_scenario, response_delay_s=0.7, turn_gain=0.9)
    c = make_controller("path", sc, paper_trajectory)
    assert c.response_delay == 0.7
    w, gust = np.array([3.0, -2.0]), np.array([0.5, 1.0])
    for phi in (0.25, -0.1, 0.0):
        x0 = np.array([10.0, -5.0, 2.0])
        y = np.array([*x0, 150.0, 23.0, phi])
        got = c._lead(x0.copy(), y, w, gust).copy()

        def f(t, x):
            return [23.0 * math.cos(x[2]) + 3.5, 23.0 * math.sin(x[2]) - 1.0,
                    0.9 * 9.81 * math.tan(phi) / 23.0]

        ref = solve_ivp(f, (0.0, 0.7), x0, rtol=1e-12, atol=1e-12).y[:, -1]
        np.testing.assert_allclose(got, ref, atol=1e-9)


def test_response_delay_is_validated(paper_scenario):
    for bad in (-0.1, 3.0, float("nan"), True, "guess"):
        with pytest.raises(ScenarioError, match="controller.response_delay_s"):
            dataclasses.replace(paper_scenario.controller, response_delay_s=bad)
        with pytest.raises(ScenarioError, match="controller.gust_lag_s"):
            dataclasses.replace(paper_scenario.controller, gust_lag_s=bad)


def test_start_parsing_takes_a_heading_and_negative_lists():
    p, h = parse_start("-30,-800,150,45")
    np.testing.assert_array_equal(p, [-30.0, -800.0, 150.0])
    assert h == pytest.approx(math.pi / 4)
    assert parse_start("1,2,150")[1] is None
    with pytest.raises(ScenarioError, match="--start"):
        parse_start("1,2,3,4,5")
    assert join_negative_values(["simulate", "--start", "-30,-800,150", "--wind", "-5,0"]) == \
        ["simulate", "--start=-30,-800,150", "--wind=-5,0"]
    assert join_negative_values(["--start", "1,2,3"]) == ["--start", "1,2,3"]


def test_tracking_retime_is_validated(paper_scenario):
    for bad in (0.0, -1.0, float("nan"), True):
        with pytest.raises(ScenarioError, match="controller.tracking_retime"):
            dataclasses.replace(paper_scenario.controller, tracking_retime=bad)


def test_speed_linear_alpha_does_not_chatter_with_a_lead(paper_scenario, paper_trajectory):
    """With a lead, ``speed-linear`` used to move the lead's virtual time by the applied α:
    a large α put the reference far ahead, which asked for a small α, and back — α
    jumped between its bounds (0.5 and 1.5) at every step, on the reference in calm air
    (the 6-DOF project's C unit test: 0.52 m off the path against ``path``'s 0.11 m).
    The reference is sampled on the nominal grid, so the lead moves it at the nominal
    rate (``SpeedInput.lead_alpha``). Here: the 3-DOF plant, a lead of 0.5 s."""
    sc = _with_controller(paper_scenario, response_delay_s=0.2, gust_lag_s=0.3)
    res, m = run_case(sc, paper_trajectory, "speed-linear")
    lo, hi = sc.controller.alpha_bounds
    a = res.alpha
    assert m.completed
    at_bound = np.mean((a <= lo + 1e-6) | (a >= hi - 1e-6))
    assert at_bound < 0.01, at_bound                       # 2026-12-20, before: most steps
    assert np.max(np.abs(np.diff(a))) < 0.2                # no jump from bound to bound
    _, m_path = run_case(sc, paper_trajectory, "path")
    _assert_rms_below(m, 1.5, m_path)
