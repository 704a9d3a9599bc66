"""3-D missions: the altitude profile h(t), its limits, and the plants and metrics that use it."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flatmpc.errors import InfeasibleTrajectoryError, ScenarioError
from flatmpc.settings.limits import Limits
from flatmpc.planning.planner import plan, verify
from flatmpc.settings.scenario import Mission, PlannerSettings
from flatmpc.formats.scenario_file import parse_scenario
from flatmpc.planning.trajectory import Trajectory

ALTS = [180.0, 210.0, 240.0, 240.0, 225.0, 210.0, 190.0, 170.0]   # paper waypoints, climbing


@pytest.fixture(scope="module")
def climbing(paper_scenario):
    wps = paper_scenario.mission.waypoints.copy()
    wps[:, 2] = ALTS
    sc = paper_scenario.with_(mission=Mission(paper_scenario.mission.start, wps))
    return sc, plan(sc.mission, sc.limits, sc.planner)


def test_the_profile_passes_every_waypoint_altitude_within_the_vertical_limits(climbing):
    sc, p = climbing
    tr = p.trajectory
    assert not tr.is_level and p.report.ok
    np.testing.assert_allclose(tr.altitude_at(tr.waypoint_times), [150.0] + ALTS, atol=1e-6)
    fine = verify(tr, sc.limits, points_per_span=200)
    assert fine.ok, fine.excess
    assert fine.climb_rate_max_abs <= sc.limits.climb_rate
    assert fine.altitude_max >= 240.0 and fine.altitude_min == pytest.approx(150.0)
    # starts level and ends level (steady flight at both ends)
    np.testing.assert_allclose(tr.altitude_at([tr.t0, tr.tf], 1), 0.0, atol=1e-6)
    np.testing.assert_allclose(tr.altitude_at([tr.t0, tr.tf], 2), 0.0, atol=1e-6)


def test_climb_rate_is_the_derivative_of_the_altitude(climbing):
    tr = climbing[1].trajectory
    t = np.linspace(tr.t0 + 1, tr.tf - 1, 400)
    eps = 1e-4
    fd = (tr.altitude_at(t + eps) - tr.altitude_at(t - eps)) / (2 * eps)
    np.testing.assert_allclose(tr.climb_rate(t), fd, atol=1e-6)


def test_a_mission_at_one_altitude_plans_exactly_as_a_planar_one(paper_scenario):
    sc = paper_scenario
    flat2d = Mission(sc.mission.start, sc.mission.waypoints[:, :2])
    pa = plan(sc.mission, sc.limits, sc.planner)
    assert pa.report.altitude_min == pa.report.altitude_max == 150.0
    assert pa.report.climb_rate_max_abs == 0.0
    a = pa.trajectory
    b = plan(flat2d, sc.limits, sc.planner).trajectory
    assert a.is_level and b.is_level
    np.testing.assert_array_equal(a.spline.c, b.spline.c)
    np.testing.assert_array_equal(a.waypoint_times, b.waypoint_times)
    assert np.all(a.altitude_at(np.linspace(a.t0, a.tf, 50)) == 150.0)


def test_a_climb_too_steep_for_its_leg_is_infeasible_with_the_reason():
    m = Mission(np.array([0.0, 0.0, 100.0]), np.array([[600.0, 0.0, 100.0], [900.0, 0.0, 300.0]]))
    with pytest.raises(InfeasibleTrajectoryError, match=r"climb of 200 m .*climb_rate = 4 m/s") as ei:
        plan(m, settings=PlannerSettings(detours=False))
    assert ei.value.constraint == "climb_rate" and ei.value.waypoint == 2


def test_the_climb_limit_is_a_setting(paper_scenario):
    """A climb that the default limit refuses plans once climb_rate allows it."""
    m = Mission(np.array([0.0, 0.0, 100.0]), np.array([[600.0, 0.0, 100.0], [1200.0, 0.0, 190.0]]))
    with pytest.raises(InfeasibleTrajectoryError):
        plan(m, Limits(climb_rate=1.0), PlannerSettings(detours=False))
    p = plan(m, Limits(climb_rate=4.0))
    assert p.report.ok and p.report.climb_rate_max_abs <= 4.0


def test_toml_limits_take_the_vertical_limits_and_name_bad_ones():
    base = {"mission": {"start": [0, 0, 100], "waypoints": [[500, 0, 120]]}}
    sc = parse_scenario({**base, "limits": {"climb_rate": 3.0, "sink_rate": 1.5,
                                            "vertical_accel": 0.8}})
    assert (sc.limits.climb_rate, sc.limits.sink_rate, sc.limits.vertical_accel) == (3.0, 1.5, 0.8)
    with pytest.raises(ScenarioError, match=r"limits\.sink_rate"):
        parse_scenario({**base, "limits": {"sink_rate": -1.0}})


@st.composite
def climbing_missions(draw):
    """Random walks of 1-4 legs of 450-700 m, each changing altitude by up to 6 % of its length."""
    n = draw(st.integers(1, 4))
    psi, pts, h = 0.0, [np.zeros(2)], [120.0]
    for i in range(n):
        if i:
            psi += draw(st.floats(-1.5, 1.5))
        d = draw(st.floats(450.0, 700.0))
        pts.append(pts[-1] + d * np.array([math.cos(psi), math.sin(psi)]))
        h.append(h[-1] + draw(st.floats(-0.06, 0.06)) * d)
    wps = np.column_stack([np.array(pts[1:]), h[1:]])
    return Mission(np.array([0.0, 0.0, 120.0]), wps)


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(climbing_missions())
def test_random_climbing_missions_plan_and_verify(mission):
    p = plan(mission)
    tr = p.trajectory
    assert verify(tr, Limits(), points_per_span=120).ok
    np.testing.assert_allclose(tr.altitude_at(tr.waypoint_times[1:]), mission.waypoints[:, 2], atol=1e-6)


def test_round_trip_keeps_the_profile_and_reads_version_1(climbing):
    tr = climbing[1].trajectory
    back = Trajectory.from_dict(tr.to_dict())
    t = np.linspace(tr.t0, tr.tf, 77)
    np.testing.assert_array_equal(back.altitude_at(t), tr.altitude_at(t))
    old = tr.to_dict()
    old["version"] = 1
    del old["altitude_coefficients"]
    v1 = Trajectory.from_dict(old)
    assert v1.is_level and v1.altitude == 150.0


def test_a_replan_in_a_climb_continues_altitude_and_its_rates(climbing):
    from flatmpc.control.replan import replan_from

    sc, p = climbing
    tr = p.trajectory
    # in the first climb, wings nearly level (a replan from a turn is tested in test_planner)
    t = np.linspace(tr.t0 + 5.0, tr.waypoint_times[1], 200)
    tau = float(t[np.argmax(np.abs(tr.climb_rate(t)) - 10.0 * np.abs(tr.input(t)[:, 1]))])
    assert abs(tr.climb_rate(tau)[0]) > 0.3 and abs(tr.input(tau)[0, 1]) < 0.1
    q, v = tr.flat(tau)[0], tr.flat(tau, 1)[0]
    d = v / np.linalg.norm(v)
    side = np.array([-d[1], d[0]])
    h = float(tr.altitude_at(tau)[0])
    wps = np.array([[*(q + 600.0 * d), h + 25.0], [*(q + 1100.0 * d + 200.0 * side), h + 40.0]])
    new = replan_from(tr, tau, wps, sc).trajectory
    for nu in (0, 1, 2):
        assert new.altitude_at(new.t0, nu)[0] == pytest.approx(tr.altitude_at(tau, nu)[0], abs=1e-6)
    assert verify(new, sc.limits).ok


@pytest.mark.parametrize("plant, alt_tol, miss_tol", [("3dof", 0.05, 0.1), ("6dof", 1.0, 2.0)])
def test_both_plants_follow_the_altitude_profile(climbing, plant, alt_tol, miss_tol):
    from flatmpc.sim.runner import run_case

    sc, p = climbing
    sim = dataclasses.replace(sc.simulation, plant=plant)
    res, met = run_case(sc.with_(simulation=sim), p.trajectory, "path")
    assert met.completed
    assert met.altitude_error_max_m < alt_tol
    # the misses are 3-D: within the tolerance only if the altitude is met at each waypoint
    assert met.max_waypoint_miss_m < miss_tol
    assert "h_ref" in res.extras
    assert res.y[:, 3].max() > 235.0


def test_waypoint_misses_are_3d_for_a_climbing_reference(climbing):
    """The same horizontal track 10 m below the profile misses every waypoint by about 10 m
    (a little less where the track climbs: its nearest point is then beside the waypoint)."""
    from flatmpc.sim.metrics import compute_metrics
    from flatmpc.sim.loop import SimResult

    sc, p = climbing
    tr = p.trajectory
    t = np.arange(tr.t0, tr.tf + 1e-9, 0.05)
    x, u = tr.state_input(t)
    y = np.column_stack([x[:, 0], x[:, 1], x[:, 2], tr.altitude_at(t) - 10.0, u])
    n = t.size
    res = SimResult(t, y, u, x, u, t, np.full(n, np.nan), np.ones(n), np.full(n, -1, int),
                    np.zeros(n), np.zeros(n, int), 0.05, "end of reference", 0.0, {},
                    {"h_ref": tr.altitude_at(t)})
    met = compute_metrics(res, tr, sc.limits)
    np.testing.assert_allclose(met.waypoint_miss_m, 10.0, atol=0.05)
    assert met.altitude_error_max_m == pytest.approx(10.0)


def test_trajectory_cli_reports_altitude(tmp_path, climbing, capsys):
    from flatmpc.cli import main

    wps = ",\n  ".join(f"[{w[0]}, {w[1]}, {w[2]}]" for w in climbing[0].mission.waypoints)
    f = tmp_path / "climb.toml"
    f.write_text(f'name = "climb"\n[mission]\nstart = [0.0, 0.0, 150.0]\nwaypoints = [\n  {wps}\n]\n')
    csv = tmp_path / "s.csv"
    assert main(["trajectory", str(f), "--json", "--samples", str(csv),
                 "--out", str(tmp_path / "o")]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["altitude_min"] == pytest.approx(150.0) and js["altitude_max"] >= 240.0
    assert 0.0 < js["climb_rate_max_abs"] <= 4.0
    head, first = csv.read_text().splitlines()[:2]
    assert head.split(",")[-1] == "h" and float(first.split(",")[-1]) == pytest.approx(150.0)
    assert (tmp_path / "o" / "reference_altitude.png").stat().st_size > 10_000


def test_simulate_cli_draws_the_altitude_of_a_climbing_scenario(tmp_path, capsys):
    from pathlib import Path

    from flatmpc.cli import main

    f = Path(__file__).resolve().parents[1] / "scenarios" / "climb.toml"
    assert main(["simulate", str(f), "--mode", "path", "--json", "--out", str(tmp_path)]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["completed"] and js["altitude_error_max_m"] < 0.05
    assert (tmp_path / "altitude.png").stat().st_size > 10_000
