"""Detours: Dubins paths, the circle primitive, and missions that only fly with a loop or a
helix (hairpins, steep climbs, a tight survey) at the default and the ArduPlane limits."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flatmpc.cli import main
from flatmpc.errors import DetourWarning, InfeasibleTrajectoryError, ScenarioError
from flatmpc.formats.scenario_file import parse_scenario
from flatmpc.planning.detours import circle_points, point_headings, turn_radius
from flatmpc.planning.dubins import dubins_path
from flatmpc.planning.planner import plan, verify
from flatmpc.settings.limits import Limits
from flatmpc.settings.profiles import PROFILES
from flatmpc.settings.scenario import Mission, PlannerSettings
from flatmpc.sim.runner import run_case

ARDUPLANE = PROFILES["arduplane"]
pose = st.tuples(st.floats(-500, 500), st.floats(-500, 500), st.floats(-4, 4))


# ------------------------------------------------------------------------- Dubins
@settings(max_examples=200, deadline=None)
@given(pose, pose, st.floats(5, 200))
def test_a_dubins_path_joins_its_poses_no_shorter_than_the_chord(a, b, r):
    p = dubins_path(a, b, r)
    end = p.end()
    assert math.hypot(end[0] - b[0], end[1] - b[1]) < 1e-6 * r
    assert abs((end[2] - b[2] + math.pi) % (2 * math.pi) - math.pi) < 1e-6
    assert p.length >= math.hypot(b[0] - a[0], b[1] - a[1]) - 1e-9
    # sampled densely, the path has the length it claims and no kink
    pts = p.sample(np.linspace(0.0, p.length, 2001))
    steps = np.hypot(*np.diff(pts[:, :2], axis=0).T)
    assert abs(steps.sum() - p.length) <= 1e-3 * p.length + 1e-9
    assert steps.max() <= p.length / 2000 * (1 + 1e-6) + 1e-9


def test_dubins_paths_of_known_shape():
    straight = dubins_path((0, 0, 0), (500, 0, 0), 50)
    assert straight.length == pytest.approx(500) and straight.turning == pytest.approx(0, abs=1e-12)
    # a U-turn onto the parallel lane one diameter east: a half circle to the right
    u = dubins_path((0, 0, 0), (0, 100, math.pi), 50)
    assert u.length == pytest.approx(math.pi * 50) and set(u.word) <= {"R", "S"}
    # the lane 20 m east (closer than a diameter): a bulb, more than a full turn in all
    bulb = dubins_path((0, 0, 0), (0, 20, math.pi), 50)
    assert bulb.word in ("LRL", "RLR") and bulb.turning > 2 * math.pi


def test_the_circle_primitive_turns_right_for_plus_one_and_climbs_linearly():
    pts = circle_points((0.0, 0.0), 100.0, +1, 0.0, 1.0, 50.0, 150.0, per_turn=4)
    np.testing.assert_allclose(np.hypot(pts[:, 0], pts[:, 1]), 100.0)
    # from north of the centre, a right (clockwise from above) turn goes east first
    np.testing.assert_allclose(pts[0, :2], [0.0, 100.0], atol=1e-9)
    np.testing.assert_allclose(pts[:, 2], [75.0, 100.0, 125.0, 150.0])
    two = circle_points((0.0, 0.0), 10.0, -1, 0.0, 2.0, 0.0, 0.0, per_turn=6, include_start=True)
    assert len(two) == 13 and two[1, 1] < 0   # a left turn goes west first


def test_a_hairpin_keeps_its_incoming_heading_and_a_gentle_turn_bisects():
    pts = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 100.0], [90.0, 0.0]])
    psi = point_headings(pts, 0.0)
    assert psi[0] == 0.0 and psi[-1] == pytest.approx(math.atan2(-100.0, -10.0))
    assert psi[1] == pytest.approx(math.pi / 4)          # a 90 degree turn: the bisector
    assert psi[2] == pytest.approx(math.pi / 2)          # a ~174 degree turn: incoming leg


# -------------------------------------------------------------------- planning
def _plan_with_detours(mission: Mission, limits: Limits = Limits()):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        p = plan(mission, limits)
    lines = [str(w.message) for w in caught if issubclass(w.category, DetourWarning)]
    return p, lines


def _assert_passes_its_own_waypoints(p, mission: Mission) -> None:
    tr = p.trajectory
    pts = np.vstack([mission.start, mission.waypoints])
    assert tr.waypoints.shape == pts.shape                 # no via point among them
    np.testing.assert_allclose(tr.flat(tr.waypoint_times), pts[:, :2], atol=1e-6)
    if not tr.is_level:
        np.testing.assert_allclose(tr.altitude_at(tr.waypoint_times), pts[:, 2], atol=1e-6)
    assert p.report.ok


def test_a_hairpin_tighter_than_the_turn_circle_plans_with_a_loop():
    # 20 m between the lanes against a tightest-turn diameter of 143 m at the default limits
    m = Mission(np.array([0.0, 0.0, 100.0]), np.array([[400.0, 0.0], [400.0, 20.0], [0.0, 20.0]]),
                start_heading=0.0)
    with pytest.raises(InfeasibleTrajectoryError):
        plan(m, settings=PlannerSettings(detours=False))
    p, lines = _plan_with_detours(m)
    _assert_passes_its_own_waypoints(p, m)
    assert p.detours and p.detours[0].kind == "turn" and p.detours[0].extra_length > 500
    assert any("detour between waypoint 0 and waypoint 1" in s for s in lines)
    # the loop really turns around: the path reaches beyond the far lane's end
    z = p.trajectory.flat(np.linspace(p.trajectory.t0, p.trajectory.tf, 3000))
    assert z[:, 0].max() > 400.0 + turn_radius(18.0, 0.43)


def test_a_climb_five_times_what_its_leg_allows_plans_with_a_helix():
    # 300 m of climb on a 300 m leg: at 9 m/s and 5 m/s of climb it needs 594 m of path
    m = Mission(np.array([0.0, 0.0, 100.0]), np.array([[300.0, 0.0, 400.0], [600.0, 0.0, 400.0]]),
                start_heading=0.0)
    p, lines = _plan_with_detours(m, ARDUPLANE)
    _assert_passes_its_own_waypoints(p, m)
    d = p.detours[0]
    assert d.kind == "helix" and d.turns >= 1 and d.leg == 0
    assert p.report.climb_rate_max_abs <= ARDUPLANE.climb_rate
    assert "helix" in lines[0] and "climb of 300 m" in lines[0]


def test_the_same_climb_plans_at_the_default_limits_with_no_useless_detour():
    # at the chapter's limits the helix's exit needs another cruise speed than the first
    # attempt's: the last detours get the whole speed search before a refusal; the straight
    # leg after it gets no turn detour (its Dubins path is the chord)
    m = Mission(np.array([0.0, 0.0, 100.0]), np.array([[300.0, 0.0, 400.0], [600.0, 0.0, 400.0]]),
                start_heading=0.0)
    p, lines = _plan_with_detours(m, Limits())
    _assert_passes_its_own_waypoints(p, m)
    assert [d.leg for d in p.detours] == [0] and "helix" in p.detours[0].kind
    assert len(lines) == 1
    assert p.report.climb_rate_max_abs <= Limits().climb_rate


def test_a_survey_with_lanes_closer_than_a_turn_diameter_plans():
    lanes = [[0.0, 0.0], [300.0, 0.0], [300.0, 30.0], [0.0, 30.0], [0.0, 60.0], [300.0, 60.0],
             [300.0, 90.0], [0.0, 90.0]]
    m = Mission(np.array([-200.0, 0.0, 100.0]), np.array(lanes), start_heading=0.0)
    p, _ = _plan_with_detours(m)
    _assert_passes_its_own_waypoints(p, m)
    assert len(p.detours) >= 3 and all(d.kind == "turn" for d in p.detours)
    assert verify(p.trajectory, Limits(), points_per_span=100).ok


def test_a_mission_that_plans_as_written_gets_no_detour():
    m = Mission(np.array([0.0, 0.0, 100.0]), np.array([[800.0, 0.0], [800.0, 800.0], [0.0, 800.0]]))
    a = plan(m)
    b = plan(m, settings=PlannerSettings(detours=False))
    assert a.detours == () and np.array_equal(a.trajectory.spline.c, b.trajectory.spline.c)


@pytest.mark.slow
@pytest.mark.parametrize("case", ["hairpin", "climb", "survey"])
def test_a_mission_with_detours_flies_within_2_m_of_every_waypoint(case):
    if case == "hairpin":
        data = {"mission": {"start": [0, 0, 100], "start_heading": 0.0,
                            "waypoints": [[400, 0], [400, 20], [0, 20]]}}
    elif case == "survey":   # lanes 30 m apart, a figure-eight of loops at the default limits
        data = {"mission": {"start": [-200, 0, 100], "start_heading": 0.0,
                            "waypoints": [[0, 0], [300, 0], [300, 30], [0, 30], [0, 60],
                                          [300, 60], [300, 90], [0, 90]]}}
    else:
        data = {"mission": {"start": [0, 0, 100], "start_heading": 0.0,
                            "waypoints": [[300, 0, 400], [600, 0, 400]]},
                "limits": {"profile": "arduplane"}}
    sc = parse_scenario(data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DetourWarning)
        p = plan(sc.mission, sc.limits, sc.planner)
    assert p.detours
    _, met = run_case(sc, p.trajectory, "path")
    assert met.completed and met.max_waypoint_miss_m < 2.0


short_missions = st.lists(st.tuples(st.floats(-150, 150), st.floats(-150, 150),
                                    st.floats(80, 220)), min_size=2, max_size=4)


# few examples: a mission refused after every detour round costs up to a minute
@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(short_missions)
def test_random_short_legs_plan_with_detours_or_refuse_with_a_reason(wps):
    """Short legs, sharp turns and steep climbs: a verified plan through every waypoint,
    or a typed error that names a point, never a crash."""
    m = Mission(np.array([0.0, 0.0, 100.0]), np.array(wps))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DetourWarning)
            p = plan(m, ARDUPLANE)
    except ScenarioError as e:
        assert "duplicate" in str(e)
        return
    except InfeasibleTrajectoryError as e:
        assert e.constraint and ("waypoint" in str(e) or "start" in str(e))
        return
    _assert_passes_its_own_waypoints(p, m)
    assert verify(p.trajectory, ARDUPLANE, points_per_span=100).ok


def test_a_leg_longer_than_200_km_is_refused_naming_its_point():
    m = Mission(np.array([0.0, 0.0, 100.0]), np.array([[500.0, 0.0], [500.0, 3.0e5]]),
                labels=("row 1", "row 2"))
    with pytest.raises(ScenarioError, match=r"^row 2: 300 km from the point before; expected "
                                            r"legs of at most 200 km"):
        plan(m)


def test_a_floor_warns_of_the_waypoints_below_it():
    sc = parse_scenario({"mission": {"start": [0, 0, 100], "floor_m": 50,
                                     "waypoints": [[500, 0, 60], [900, 0, 20], [900, 500, 30]]}})
    assert sc.warnings == ("waypoints below mission.floor_m = 50 m: waypoint 1 at 20 m, "
                           "waypoint 2 at 30 m",)
    assert parse_scenario({"mission": {"start": [0, 0, 100], "floor_m": 10,
                                       "waypoints": [[500, 0, 60]]}}).warnings == ()


# -------------------------------------------------------------------- profiles
def test_a_profile_sets_the_limits_and_keys_override_it():
    base = {"mission": {"start": [0, 0, 100], "waypoints": [[500, 0]]}}
    sc = parse_scenario({**base, "limits": {"profile": "arduplane", "bank": 0.5}})
    assert sc.limits.airspeed_min == 9.0 and sc.limits.climb_rate == 5.0 and sc.limits.bank == 0.5
    assert parse_scenario(base, profile="arduplane").limits == ARDUPLANE
    assert parse_scenario(base).limits == Limits() == PROFILES["aerosonde"]
    with pytest.raises(ScenarioError, match=r"limits\.profile: expected one of aerosonde, "
                                            r"arduplane, got 'cessna'"):
        parse_scenario({**base, "limits": {"profile": "cessna"}})


def test_the_cli_reports_detours_as_warning_lines_and_in_the_json(tmp_path, capsys):
    f = tmp_path / "hairpin.toml"
    f.write_text('[mission]\nstart = [0, 0, 100]\nstart_heading = 0.0\n'
                 'waypoints = [[400, 0], [400, 20], [0, 20]]\n')
    assert main(["trajectory", str(f), "--json"]) == 0
    out, err = capsys.readouterr()
    d = json.loads(out)["detours"]
    assert len(d) == 1 and d[0]["kind"] == "turn" and d[0]["from"] == "waypoint 0"
    assert "flatmpc trajectory: warning: detour between waypoint 0 and waypoint 1" in err
    f.write_text(f.read_text() + "[planner]\ndetours = false\n")
    assert main(["trajectory", str(f), "--json"]) == 2
    assert "no trajectory meets" in capsys.readouterr().err
    assert main(["trajectory", str(f), "--json", "--profile", "arduplane"]) == 0
    assert json.loads(capsys.readouterr().out)["detours"] == []


@pytest.mark.slow
def test_simulate_reports_the_detours_it_flew(tmp_path, capsys):
    f = tmp_path / "hairpin.toml"
    f.write_text('[mission]\nstart = [0, 0, 100]\nstart_heading = 0.0\n'
                 'waypoints = [[400, 0], [400, 20], [0, 20]]\n')
    assert main(["simulate", str(f), "--plant", "3dof", "--mode", "path", "--json"]) == 0
    out, err = capsys.readouterr()
    summary = json.loads(out)
    assert [d["kind"] for d in summary["detours"]] == ["turn"]
    assert summary["completed"] and summary["max_waypoint_miss_m"] < 2.0
    assert "flatmpc simulate: warning: detour between waypoint 0 and waypoint 1" in err
