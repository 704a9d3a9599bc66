"""Loiters flown as circles: the circle points of each loiter kind, their radius and
direction, and a mission file with loiters that plans and flies through them."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from flatmpc.errors import DetourWarning
from flatmpc.formats.missions import read_mission_file
from flatmpc.formats.scenario_file import load_scenario
from flatmpc.planning.loiters import Loiter, expand_loiters, loiter_radius
from flatmpc.planning.planner import plan
from flatmpc.settings.limits import Limits
from flatmpc.settings.profiles import PROFILES
from flatmpc.settings.scenario import Mission
from flatmpc.sim.runner import run_case

AP = PROFILES["arduplane"]
M = Mission(np.array([0.0, 0.0, 100.0]), np.array([[1000.0, 0.0, 100.0], [1000.0, 1000.0, 100.0]]),
            labels=("row 1", "row 2"))


def _angles(pts: np.ndarray, centre: np.ndarray) -> np.ndarray:
    return np.unwrap(np.arctan2(pts[:, 1] - centre[1], pts[:, 0] - centre[0]))


def test_turns_are_points_on_the_circle_entered_nearest_the_point_before():
    m, notes = expand_loiters(M, [Loiter(0, "turns", 2.0, 120.0, +1)], AP)
    circle = m.waypoints[:-1]
    assert len(circle) == 13 and not notes                # 2 turns, 6 a turn, and the entry
    np.testing.assert_allclose(np.hypot(*(circle[:, :2] - [1000.0, 0.0]).T), 120.0)
    np.testing.assert_allclose(circle[0, :2], [880.0, 0.0], atol=1e-9)   # toward the start
    ang = _angles(circle, M.waypoints[0])
    assert np.all(np.diff(ang) > 0) and ang[-1] - ang[0] == pytest.approx(4 * math.pi)  # clockwise
    assert m.labels[0] == "row 1 (loiter 1/13)" and m.labels[-1] == "row 2"
    np.testing.assert_allclose(m.waypoints[-1], M.waypoints[1])


def test_a_negative_radius_turns_counter_clockwise_and_a_tight_one_is_widened():
    m, notes = expand_loiters(M, [Loiter(0, "turns", 1.0, 20.0, -1)], AP)
    circle = m.waypoints[:-1]
    assert np.all(np.diff(_angles(circle, M.waypoints[0])) < 0)
    r = loiter_radius(AP)
    assert 55.0 < r < 65.0                                  # ArduPlane's WP_LOITER_RAD: 60 m
    np.testing.assert_allclose(np.hypot(*(circle[:, :2] - [1000.0, 0.0]).T), r)
    assert notes == [f"row 1: loiter radius 20 m widened to the vehicle's {r:.0f} m"]
    m0, notes0 = expand_loiters(M, [Loiter(0, "turns", 1.0, 0.0, 1)], AP)
    assert not notes0 and np.hypot(*(m0.waypoints[0, :2] - [1000.0, 0.0])) == pytest.approx(r)


def test_time_counts_turns_at_the_cruise_speed_and_to_altitude_climbs_at_the_limit():
    m, _ = expand_loiters(M, [Loiter(0, "time", 2 * math.pi * 100.0 / 10.0 * 3, 100.0, 1)], AP,
                          cruise_speed=10.0)
    assert len(m.waypoints) - 1 == 3 * 6 + 1              # 3 turns at 10 m/s
    climb = Mission(M.start, np.array([[1000.0, 0.0, 400.0], [1000.0, 1000.0, 400.0]]))
    m2, _ = expand_loiters(climb, [Loiter(0, "to_altitude", 0.0, 100.0, 1)], AP, cruise_speed=15.0)
    helix = m2.waypoints[:-1]
    assert helix[0, 2] == 100.0 and helix[-1, 2] == 400.0 and np.all(np.diff(helix[:, 2]) > 0)
    turns = (len(helix) - 1) / 6
    # 300 m at 5 m/s with 30 % in reserve at 15 m/s: 1170 m of path, two turns of 628 m
    assert turns == math.ceil(1.3 * 300.0 / 5.0 * 15.0 / (2 * math.pi * 100.0)) == 2


def test_an_unlimited_loiter_ends_the_mission_after_one_turn():
    m, _ = expand_loiters(M, [Loiter(0, "unlimited", 0.0, 100.0, 1)], AP)
    assert len(m.waypoints) == 7 and m.labels[-1] == "row 1 (loiter 7/7)"


WPL = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t47.000000\t8.000000\t400.000000\t1
1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t60.000000\t1
2\t0\t3\t16\t0\t0\t0\t0\t47.006000\t8.000000\t60.000000\t1
3\t0\t3\t18\t2\t0\t-80\t0\t47.006000\t8.010000\t60.000000\t1
4\t0\t3\t31\t0\t90\t0\t0\t47.000000\t8.010000\t120.000000\t1
5\t0\t3\t16\t0\t0\t0\t0\t47.000000\t8.003000\t120.000000\t1
"""


def test_a_mission_file_flies_its_loiters_as_circles(tmp_path):
    f = tmp_path / "loiters.waypoints"
    f.write_text(WPL)
    sc = load_scenario(str(f), "arduplane")
    labels = sc.mission.labels
    assert sum("row 3 (loiter" in x for x in labels) == 13          # 2 turns
    assert sum("row 4 (loiter" in x for x in labels) >= 7           # a helix up 60 m
    assert not any("loiter" in w and "centres" in w for w in sc.warnings)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DetourWarning)
        p = plan(sc.mission, sc.limits, sc.planner)
    assert p.report.ok
    i = labels.index("row 3 (loiter 1/13)")
    mf = read_mission_file(f)
    centre = mf.waypoints[mf.loiters[0].waypoint, :2]      # row 3, as the file places it
    ring = sc.mission.waypoints[i:i + 13, :2]
    mid = ring[:12].mean(axis=0)                      # two whole turns: the centre
    assert np.allclose(np.hypot(*(ring - mid).T), 80.0, atol=1e-6)
    assert np.allclose(mid, centre, atol=1.0)


@pytest.mark.slow
def test_a_mission_with_loiters_flies_through_every_circle_point(tmp_path):
    f = tmp_path / "loiters.waypoints"
    f.write_text(WPL)
    sc = load_scenario(str(f), "arduplane")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DetourWarning)
        p = plan(sc.mission, sc.limits, sc.planner)
    _, met = run_case(sc.with_(simulation=sc.simulation), p.trajectory, "path")
    assert met.completed and met.max_waypoint_miss_m < 2.0
    assert len(met.waypoint_miss_m) == len(sc.mission.waypoints)


def test_hold_s_holds_an_unlimited_loiter_and_belongs_to_a_mission_file(tmp_path):
    from flatmpc.errors import ScenarioError
    from flatmpc.formats.scenario_file import parse_scenario

    f = tmp_path / "hold.waypoints"
    f.write_text(WPL.replace("5\t0\t3\t16\t", "5\t0\t3\t17\t"))   # the last: LOITER_UNLIM
    one = parse_scenario({"mission": {"file": str(f)}, "limits": {"profile": "arduplane"}})
    held = parse_scenario({"mission": {"file": str(f), "hold_s": 300.0},
                           "limits": {"profile": "arduplane"}})
    n1 = sum("row 5 (loiter" in x for x in one.mission.labels)
    n2 = sum("row 5 (loiter" in x for x in held.mission.labels)
    r, v = loiter_radius(AP), 0.5 * (AP.airspeed_min + AP.airspeed_max)
    assert n1 == 7 and n2 == math.ceil(6 * 300.0 * v / (2 * math.pi * r)) + 1
    with pytest.raises(ScenarioError, match=r"mission.hold_s: only for a mission file"):
        parse_scenario({"mission": {"start": [0, 0, 100], "waypoints": [[500, 0]], "hold_s": 9}})


def test_default_limits_widen_the_loiter_to_the_aerosonde_radius():
    assert loiter_radius(Limits()) > 150.0
