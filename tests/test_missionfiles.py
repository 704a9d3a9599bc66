"""Mission files in (QGroundControl .plan, MAVLink WPL 110), geodata out.

Positions are written as latitude/longitude with :func:`flatmpc.geo.to_geodetic` from
known local points and must come back to those points; every supported item, frame and
note has its own test, and so has every kind of malformed file (one line, naming the item).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flatmpc.cli import main
from flatmpc.errors import ScenarioError
from flatmpc.geo import Origin, to_geodetic
from flatmpc.formats.missions import MERGE_RADIUS_M, parse_plan, parse_wpl, read_mission_file
from flatmpc.formats.scenario_file import load_scenario

HOME = Origin(47.0, 8.0, 400.0)
POS_M = 1e-6          # lat/lon written with full float precision come back to this [m]
SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def item(command, n=0.0, e=0.0, alt=50.0, frame=3, p=(0, 0, 0, None), origin=HOME):
    """A SimpleItem at local (n, e) (lat/lon 0, 0 when n is None)."""
    if n is None:
        lat = lon = 0.0
    else:
        la, lo, _ = to_geodetic(origin, n, e, 0.0)
        lat, lon = float(la), float(lo)
    return {"type": "SimpleItem", "command": command, "frame": frame, "autoContinue": True,
            "params": [*p, lat, lon, alt]}


def do(command, *params):
    return {"type": "SimpleItem", "command": command, "frame": 2,
            "params": [*params, *[0] * (7 - len(params))]}


def plan_data(items, home=HOME):
    return {"fileType": "Plan", "version": 1, "mission": {
        "plannedHomePosition": [home.lat_deg, home.lon_deg, home.alt_m], "items": items}}


LOOP = [(600, 0), (600, 600), (0, 600)]


# --------------------------------------------------------------------------- items
def test_waypoints_in_the_relative_frame_and_the_start():
    mf = parse_plan(plan_data([item(16, n, e, 60 + 10 * i) for i, (n, e) in enumerate(LOOP)]))
    np.testing.assert_allclose(mf.waypoints[:, :2], LOOP, atol=POS_M)
    np.testing.assert_allclose(mf.waypoints[:, 2], [60, 70, 80])
    # no takeoff: the mission starts at home, at the first waypoint's altitude
    np.testing.assert_allclose(mf.start, [0, 0, 60], atol=POS_M)
    assert mf.home == HOME == mf.origin and mf.notes == () and mf.warning() is None
    assert mf.labels == ("mission.items[0]", "mission.items[1]", "mission.items[2]")


def test_amsl_frame_subtracts_the_home_altitude_and_terrain_is_named():
    mf = parse_plan(plan_data([item(16, 600, 0, 460.0, frame=0), item(16, 600, 600, 70, frame=10),
                               item(16, 0, 600, 80, frame=6), item(16, 0, 0, 475.0, frame=5)]))
    np.testing.assert_allclose(mf.waypoints[:, 2], [60, 70, 80, 75])
    assert mf.warning() == ("<plan>: terrain-relative altitudes (frame 10/11) taken as relative "
                            "to home (no terrain model): NAV_WAYPOINT (16) at mission.items[1]")


def test_loiters_are_read_with_their_turns_time_radius_and_direction():
    """Each loiter is read at its centre with what it asks (MAVLink's parameters; a
    negative radius turns counter-clockwise); NAV_LOITER_UNLIM ends the mission after one
    turn (the autopilot would hold there)."""
    items = [item(18, *LOOP[0], p=(3, 0, -80, 0)), item(19, *LOOP[1], p=(45, 0, 0, 0)),
             item(31, *LOOP[2], alt=90, p=(0, 120, 0, 0)), item(17, 0, 0, 50, p=(0, 0, 70, 0)),
             item(16, 300, 300)]
    mf = parse_plan(plan_data(items))
    assert len(mf.waypoints) == 4
    assert [(lo.kind, lo.waypoint, lo.amount, lo.radius, lo.direction) for lo in mf.loiters] == [
        ("turns", 0, 3.0, 80.0, -1), ("time", 1, 45.0, 0.0, 1), ("to_altitude", 2, 0.0, 120.0, 1),
        ("unlimited", 3, 0.0, 70.0, 1)]
    w = mf.warning()
    assert "held for one turn, then the mission ends: NAV_LOITER_UNLIM (17) at mission.items[3]" in w
    assert "not flown after NAV_LOITER_UNLIM (17): NAV_WAYPOINT (16) at mission.items[4]" in w


def test_takeoff_without_a_position_sets_the_start_altitude():
    mf = parse_plan(plan_data([item(22, None, alt=45)] + [item(16, n, e, 60) for n, e in LOOP]))
    np.testing.assert_allclose(mf.start, [0, 0, 45], atol=POS_M)
    assert len(mf.waypoints) == 3 and mf.notes == ()


def test_takeoff_with_a_climb_out_point_is_a_waypoint():
    mf = parse_plan(plan_data([item(22, 400, 0, 45)] + [item(16, n, e, 60) for n, e in LOOP]))
    np.testing.assert_allclose(mf.start, [0, 0, 45], atol=POS_M)
    np.testing.assert_allclose(mf.waypoints[0], [400, 0, 45], atol=POS_M)
    assert mf.labels[0] == "mission.items[0]" and len(mf.waypoints) == 4


def test_consecutive_duplicates_are_merged_and_named():
    """A takeoff at home, then a waypoint over the same spot: one point, the later altitude."""
    items = [item(22, 0, 0, 40), item(16, 1.0, 0, 55), item(16, 600, 0, 60),
             item(16, 600 + 0.5 * MERGE_RADIUS_M, 0, 70), item(16, 600, 600, 70)]
    mf = parse_plan(plan_data(items))
    np.testing.assert_allclose(mf.start, [0, 0, 55], atol=POS_M)
    np.testing.assert_allclose(mf.waypoints, [[600, 0, 70], [600, 600, 70]], atol=POS_M)
    w = mf.warning()
    assert "merged points less than 10 m from the point before" in w
    assert "mission.items[1] into the start" in w and "mission.items[0] into the start" in w
    assert "mission.items[3] into mission.items[2]" in w
    # and the planner takes it (it refuses points closer than 1 m)
    from flatmpc.planning.planner import plan
    from flatmpc.settings.scenario import Mission

    assert plan(Mission(mf.start, mf.waypoints)).report.ok


def test_return_to_launch_is_home_at_the_last_altitude_and_ends_the_mission():
    items = [item(16, n, e, 60 + 10 * i) for i, (n, e) in enumerate(LOOP)]
    mf = parse_plan(plan_data(items + [do(20), item(16, 300, 300), do(178, 0, 20)]))
    np.testing.assert_allclose(mf.waypoints[-1], [0, 0, 80], atol=POS_M)
    assert mf.labels[-1] == "mission.items[3] (home)" and len(mf.waypoints) == 4
    assert mf.warning() == ("<plan>: not flown after NAV_RETURN_TO_LAUNCH (20): NAV_WAYPOINT (16) "
                            "at mission.items[4], DO_CHANGE_SPEED (178) at mission.items[5]")


def test_land_is_the_last_point():
    items = [item(16, n, e, 60) for n, e in LOOP] + [item(21, -600, 600, 0), item(16, 0, 0)]
    mf = parse_plan(plan_data(items))
    np.testing.assert_allclose(mf.waypoints[-1], [-600, 600, 0], atol=POS_M)
    assert "not flown after NAV_LAND (21): NAV_WAYPOINT (16) at mission.items[4]" in mf.warning()
    mf2 = parse_plan(plan_data([item(16, n, e, 60) for n, e in LOOP] + [item(21, None, alt=0)]))
    assert len(mf2.waypoints) == 3
    assert ("mission ends at the point before: NAV_LAND (21) without a position at "
            "mission.items[3]") in mf2.warning()


def test_change_speed_sets_the_cruise_speed_the_longest_commanded_wins():
    legs = [(600, 0), (600, 600), (0, 600), (0, 1800), (900, 1800)]
    base = [item(16, n, e) for n, e in legs]
    assert parse_plan(plan_data(base)).cruise_speed is None
    one = parse_plan(plan_data([do(178, 0, 21.5, -1)] + base))
    assert one.cruise_speed == 21.5 and one.notes == ()
    # 20 m/s over the first 1800 m, 24 m/s over the last 2100 m: 24 wins
    two = parse_plan(plan_data([do(178, 1, 20)] + base[:3] + [do(178, 0, 24)] + base[3:]))
    assert two.cruise_speed == 24.0
    assert ("one cruise speed flown (24 m/s, commanded over the longest part of the path): "
            "DO_CHANGE_SPEED (178) 20 m/s at mission.items[0]") in two.warning()
    # climb speed (type 2) and "no change" (-1) are not cruise speeds
    other = parse_plan(plan_data([do(178, 2, 3), do(178, 0, -1)] + base))
    assert other.cruise_speed is None
    assert "DO_CHANGE_SPEED (178) (speed type 2, speed 3) at mission.items[0]" in other.warning()


def test_survey_is_flown_through_its_stored_items():
    survey = {"type": "ComplexItem", "complexItemType": "survey", "version": 5,
              "polygon": [[47.0, 8.0], [47.01, 8.0], [47.01, 8.01]],
              "TransectStyleComplexItem": {"version": 2, "Items": [
                  item(16, 600, 0, 80), do(206, 25, 0, 1), item(16, 600, 600, 80),
                  do(206, 0, 0, 1), item(16, 0, 600, 80)]}}
    landing = {"type": "ComplexItem", "complexItemType": "fwLandingPattern"}
    mf = parse_plan(plan_data([item(22, None, alt=60), survey, landing]))
    np.testing.assert_allclose(mf.waypoints[:, :2], LOOP, atol=POS_M)
    assert mf.labels[1] == "mission.items[1].TransectStyleComplexItem.Items[2]"
    w = mf.warning()
    assert w.count("\n") == 0 and w.startswith("<plan>: not flown: ")
    assert ("DO_SET_CAM_TRIGG_DIST (206) at mission.items[1].TransectStyleComplexItem.Items[1], "
            "mission.items[1].TransectStyleComplexItem.Items[3]") in w
    assert "ComplexItem 'fwLandingPattern' (it stores no mission items) at mission.items[2]" in w


def test_unsupported_items_are_named_in_one_line():
    items = [do(530, 0, 2), item(22, None, alt=50), do(178, 0, 22)] + \
            [item(16, n, e, 60) for n, e in LOOP] + [do(183, 9, 1500), do(112, 5), item(19, 0, 0, 60)]
    mf = parse_plan(plan_data(items), "/tmp/x/survey.plan")
    assert len(mf.notes) == 1
    w = mf.warning()
    assert "\n" not in w
    assert w == ("survey.plan: not flown: SET_CAMERA_MODE (530) at mission.items[0], "
                 "DO_SET_SERVO (183) at mission.items[6], CONDITION_DELAY (112) at mission.items[7]")
    # the loiter is flown (as a circle, by the scenario): read with its time and radius
    (lo,) = mf.loiters
    assert (lo.kind, lo.waypoint, mf.labels[lo.waypoint]) == ("time", 3, "mission.items[8]")


def test_wpl_110_row_zero_is_home():
    rows = ["QGC WPL 110",
            "0\t1\t0\t16\t0\t0\t0\t0\t47.000000000\t8.000000000\t400.0\t1",
            "1\t0\t3\t22\t15\t0\t0\t0\t0\t0\t50\t1",
            "2\t0\t2\t178\t0\t23\t-1\t0\t0\t0\t0\t1"]
    for i, (n, e) in enumerate(LOOP):
        la, lo, _ = to_geodetic(HOME, n, e, 0.0)
        frame, alt = (0, 470.0) if i == 1 else (3, 60.0)
        rows.append(f"{i + 3}\t0\t{frame}\t16\t0\t0\t0\t0\t{float(la)!r}\t{float(lo)!r}\t{alt}\t1")
    rows.append("6\t0\t3\t20\t0\t0\t0\t0\t0\t0\t0\t1")
    mf = parse_wpl("\n".join(rows) + "\n", "m.waypoints")
    assert mf.home == HOME and mf.cruise_speed == 23.0 and mf.notes == ()
    np.testing.assert_allclose(mf.start, [0, 0, 50], atol=POS_M)
    np.testing.assert_allclose(mf.waypoints, [[600, 0, 60], [600, 600, 70], [0, 600, 60], [0, 0, 60]],
                               atol=POS_M)
    assert mf.labels == ("row 3", "row 4", "row 5", "row 6 (home)")


def test_another_origin_moves_the_frame():
    other = Origin(47.0, 8.0, 380.0)
    mf = parse_plan(plan_data([item(16, n, e, 60) for n, e in LOOP]), origin=other)
    assert mf.origin == other and mf.home == HOME
    np.testing.assert_allclose(mf.waypoints[:, 2], 80.0)   # 60 m above a home 20 m higher


# --------------------------------------------------------------------------- malformed
def _err(data_or_text, match, name="bad.plan"):
    with pytest.raises(ScenarioError) as ei:
        if isinstance(data_or_text, str):
            parse_wpl(data_or_text, name)
        else:
            parse_plan(data_or_text, name)
    msg = str(ei.value)
    assert "\n" not in msg and msg.startswith(f"{name}: "), msg
    assert match in msg, msg


def test_malformed_plans_name_the_item():
    good = [item(16, n, e) for n, e in LOOP]
    _err({"fileType": "Fence"}, "fileType: expected 'Plan'")
    _err({"fileType": "Plan", "mission": {"items": good}}, "mission.plannedHomePosition: expected")
    _err(plan_data(good, Origin(0.0, 0.0, 0.0)), "home position is 0°, 0° (not set)")
    bad = [*good]
    bad[1] = {**good[1], "params": [0, 0, 0]}
    _err(plan_data(bad), "mission.items[1].params: expected 7 parameters")
    bad[1] = {**good[1], "params": [0, 0, 0, 0, 123.0, 8.0, 50]}
    _err(plan_data(bad), "mission.items[1]: params[4]: expected a latitude in [-90, 90], got 123.0")
    bad[1] = {**good[1], "params": [0, 0, 0, 0, 47.0, 8.0, None]}
    _err(plan_data(bad), "mission.items[1]: params[6]: expected an altitude, got null")
    bad[1] = {**good[1], "frame": 1}
    _err(plan_data(bad), "mission.items[1]: frame 1 (LOCAL_NED) is not supported for NAV_WAYPOINT (16)")
    bad[1] = {**good[1], "command": "16"}
    _err(plan_data(bad), "mission.items[1].command: expected a MAV_CMD number, got '16'")
    bad[1] = {"type": "Fancy"}
    _err(plan_data(bad), "mission.items[1].type: expected 'SimpleItem' or 'ComplexItem', got 'Fancy'")
    survey = {"type": "ComplexItem", "complexItemType": "survey",
              "TransectStyleComplexItem": {"Items": [good[0], {**good[1], "params": [1]}]}}
    _err(plan_data([survey]),
         "mission.items[0].TransectStyleComplexItem.Items[1].params: expected 7 parameters")
    _err(plan_data([do(178, 0, 20)]), "mission.items: no waypoint to fly")
    _err(plan_data([do(20)]), "mission.items[0]: NAV_RETURN_TO_LAUNCH (20) before any waypoint")
    _err(plan_data([item(16, 2.0, 0)]), "every waypoint is within 10 m of the home position")


def test_malformed_wpl_names_the_line():
    home = "0\t1\t0\t16\t0\t0\t0\t0\t47.0\t8.0\t400.0\t1"
    _err("QGC WPL 120\n" + home, "line 1: expected the header 'QGC WPL 110'", "m.waypoints")
    _err(f"QGC WPL 110\n{home}\n1\t0\t3\t16\t0\t0\t0\t47.01\t8.0\t50\t1",
         "line 3: expected 12 fields", "m.waypoints")
    _err(f"QGC WPL 110\n{home}\n1\t0\t3\t16\t0\t0\t0\t0\tabc\t8.0\t50\t1",
         "line 3: expected integers and numbers", "m.waypoints")
    _err("QGC WPL 110\n", "no home row", "m.waypoints")


def test_unreadable_files(tmp_path):
    p = tmp_path / "broken.plan"
    p.write_text('{"fileType": "Plan", "mission": ')
    with pytest.raises(ScenarioError, match=r"broken.plan: not valid JSON \(Expecting value at line 1"):
        read_mission_file(p)
    with pytest.raises(ScenarioError, match="no such mission file"):
        read_mission_file(tmp_path / "nope.waypoints")


# --------------------------------------------------------------------------- scenarios
def write_plan(path: Path, items, home=HOME) -> Path:
    path.write_text(json.dumps(plan_data(items, home)))
    return path


def test_a_plan_is_a_scenario_with_the_default_limits(tmp_path):
    f = write_plan(tmp_path / "loop.plan", [do(178, 0, 30)] + [item(16, n, e, 60) for n, e in LOOP])
    sc = load_scenario(f)
    assert sc.name == "loop" and sc.origin == HOME and sc.limits.airspeed_max == 25.0
    assert sc.planner.cruise_speed == 25.0            # 30 m/s clipped to the limits, and said so
    assert sc.warnings == ("loop.plan: commanded speed 30 m/s outside limits.airspeed [18, 25]: "
                           "cruise speed 25 m/s",)


def test_a_toml_flies_a_mission_file_with_its_own_limits(tmp_path):
    (tmp_path / "m").mkdir()
    write_plan(tmp_path / "m" / "loop.plan", [do(178, 0, 22), do(206, 20)] +
               [item(16, n, e, 60) for n, e in LOOP])
    toml = tmp_path / "m" / "survey.toml"
    toml.write_text('[mission]\nfile = "loop.plan"\n[limits]\nairspeed = [16.0, 21.0]\n'
                    '[controller]\nTe = 0.02\n')
    sc = load_scenario(toml)
    assert sc.limits.airspeed_max == 21.0 and sc.controller.Te == 0.02 and sc.origin == HOME
    assert sc.planner.cruise_speed == 21.0
    assert sc.warnings == ("loop.plan: not flown: DO_SET_CAM_TRIGG_DIST (206) at mission.items[1]; "
                           "commanded speed 22 m/s outside limits.airspeed [16, 21]: cruise speed 21 m/s",)
    np.testing.assert_allclose(sc.mission.waypoints[:, :2], LOOP, atol=POS_M)
    # the scenario's own planner.cruise_speed wins over the file's
    toml.write_text('[mission]\nfile = "loop.plan"\n[planner]\ncruise_speed = 19.0\n')
    sc2 = load_scenario(toml)
    assert sc2.planner.cruise_speed == 19.0
    assert sc2.warnings == ("loop.plan: not flown: DO_SET_CAM_TRIGG_DIST (206) at mission.items[1]",)


def test_toml_mission_origins_and_errors(tmp_path):
    t = tmp_path / "o.toml"
    t.write_text('[mission]\nstart = [0, 0, 100]\nwaypoints = [[600, 0], [600, 600]]\n'
                 'origin = [47.0, 8.0, 400.0]\n')
    assert load_scenario(t).origin == HOME
    assert load_scenario(SCENARIOS / "climb.toml").origin is None
    for text, match in [
        ('[mission]\nfile = "x.plan"\nwaypoints = [[1, 2]]\n', "mission.waypoints: give either 'file'"),
        ('[mission]\nfile = "missing.plan"\n', "missing.plan: no such mission file"),
        ('[mission]\nfile = 3\n', "mission.file: expected the path of a mission file"),
        ('[mission]\nstart = [0, 0]\nwaypoints = [[600, 0]]\norigin = [95, 0, 0]\n',
         "mission.origin.lat_deg: expected a value in [-90, 90]"),
    ]:
        t.write_text(text)
        with pytest.raises(ScenarioError, match=match.replace("[", r"\[").replace("(", r"\(")):
            load_scenario(t)


def test_a_malformed_file_in_a_toml_names_both(tmp_path):
    write_plan(tmp_path / "bad.plan", [item(16, 600, 0, 60, frame=1)])
    (tmp_path / "s.toml").write_text('[mission]\nfile = "bad.plan"\n')
    with pytest.raises(ScenarioError) as ei:
        load_scenario(tmp_path / "s.toml")
    assert str(ei.value) == (f"{tmp_path / 's.toml'}: mission.file: bad.plan: mission.items[0]: "
                             "frame 1 (LOCAL_NED) is not supported for NAV_WAYPOINT (16); expected "
                             "a global frame (0, 3, 5, 6, 10 or 11)")


@pytest.mark.parametrize("name", ["zurich-survey.plan", "cmac-loop.waypoints"])
def test_the_example_files_plan(name, capsys):
    assert main(["trajectory", str(SCENARIOS / name), "--json"]) == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    sc = load_scenario(SCENARIOS / name)
    assert out["origin"] == sc.origin.as_dict()
    np.testing.assert_allclose(out["waypoints"], sc.mission.waypoints)
    assert out["max_violation"] == 0.0 and out["waypoint_error_max_m"] < 1e-6
    assert out["altitude_max"] - out["altitude_min"] > 40.0     # several altitudes
    warn = [ln for ln in cap.err.splitlines() if ln]
    assert warn == [f"flatmpc trajectory: warning: {w}" for w in sc.warnings]


def test_cli_json_of_a_toml_has_no_origin(capsys):
    assert main(["trajectory", str(SCENARIOS / "climb.toml"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["origin"] is None and len(out["waypoints"]) == 8 and len(out["waypoints"][0]) == 3


def test_cli_malformed_file_is_one_line(tmp_path):
    f = write_plan(tmp_path / "survey.plan", [item(16, 600, 0), {**item(16, 600, 600), "params": [1]}])
    r = subprocess.run([sys.executable, "-m", "flatmpc.cli", "trajectory", str(f)],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr == ("flatmpc trajectory: error: survey.plan: mission.items[1].params: expected "
                        "7 parameters, got [1]\n")


def test_the_origin_is_kept_with_the_trajectory(tmp_path):
    from flatmpc.formats.results import load_trajectory, save_trajectory
    from flatmpc.planning.planner import plan
    from flatmpc.planning.trajectory import Trajectory

    sc = load_scenario(SCENARIOS / "cmac-loop.waypoints")
    traj = plan(sc.mission, sc.limits, sc.planner).trajectory
    assert traj.origin is None
    traj = traj.with_origin(sc.origin)
    save_trajectory(tmp_path / "t.npz", traj)
    back = load_trajectory(tmp_path / "t.npz")
    assert back.origin == sc.origin
    np.testing.assert_array_equal(back.spline.c, traj.spline.c)
    d = traj.to_dict()
    del d["origin"]                       # a version-2 file written before origins
    assert Trajectory.from_dict(d).origin is None


# --------------------------------------------------------------------------- geodata out
GEO_M = 2e-4      # coordinates written to 1e-9 deg (0.1 mm), converted back [m]


def loop_toml(tmp_path: Path) -> Path:
    write_plan(tmp_path / "loop.plan", [item(22, None, alt=50), do(178, 0, 21)]
               + [item(16, n, e, 60 + 15 * i) for i, (n, e) in enumerate(LOOP)] + [do(20)])
    t = tmp_path / "loop.toml"
    t.write_text('[mission]\nfile = "loop.plan"\n[controller]\nTe = 0.05\n')
    return t


def _local(origin: Origin, coords) -> np.ndarray:
    from flatmpc.geo import to_local

    c = np.asarray(coords, float)
    return np.column_stack(to_local(origin, c[:, 1], c[:, 0], c[:, 2]))


def test_simulate_out_writes_geodata_that_pass_the_waypoints(tmp_path, capsys):
    import xml.etree.ElementTree as ET

    from flatmpc.formats.results import load_result, load_trajectory
    from flatmpc.sim.metrics import polyline_distance

    out = tmp_path / "o"
    assert main(["simulate", str(loop_toml(tmp_path)), "--mode", "path", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["origin"] == {"lat": 47.0, "lon": 8.0, "alt": 400.0} and metrics["completed"]
    assert load_result(out / "result.npz").meta["origin"] == metrics["origin"]
    assert load_trajectory(out / "trajectory.npz").origin == HOME
    assert (out / "map.png").stat().st_size > 10_000

    fc = json.loads((out / "flight.geojson").read_text())
    assert fc["type"] == "FeatureCollection" and fc["properties"]["origin_source"] == "scenario"
    lines = {f["properties"]["kind"]: f for f in fc["features"] if f["geometry"]["type"] == "LineString"}
    points = [f for f in fc["features"] if f["properties"]["kind"] == "waypoint"]
    assert set(lines) == {"reference", "flight"}
    assert lines["flight"]["properties"]["max_waypoint_miss_m"] == metrics["max_waypoint_miss_m"]
    assert [p["properties"]["index"] for p in points] == [0, 1, 2, 3]      # RTL: home is WP 3
    # [lon, lat, alt AMSL]: the waypoints back in the local frame are the mission's ...
    wps = np.array([p["geometry"]["coordinates"] for p in points])
    sc = load_scenario(tmp_path / "loop.toml")
    np.testing.assert_allclose(_local(HOME, wps), sc.mission.waypoints, atol=GEO_M)
    # ... and the flown track, converted back, passes each as close as the metrics say
    flown = _local(HOME, lines["flight"]["geometry"]["coordinates"])
    miss = polyline_distance(sc.mission.waypoints, flown)
    np.testing.assert_allclose(miss, metrics["waypoint_miss_m"], rtol=0, atol=GEO_M)
    assert max(miss) < 0.05
    ref = _local(HOME, lines["reference"]["geometry"]["coordinates"])
    assert polyline_distance(sc.mission.waypoints, ref).max() < GEO_M    # the reference passes them exactly
    assert json.loads((out / "reference.geojson").read_text())["features"][0]["geometry"] == \
        lines["reference"]["geometry"]

    kml = ET.parse(out / "flight.kml").getroot()
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    names = [pm.find("k:name", ns).text for pm in kml.iter("{http://www.opengis.net/kml/2.2}Placemark")]
    assert names == ["reference", "flown", "start", "WP 0", "WP 1", "WP 2", "WP 3"]
    coords = kml.find(".//k:LineString/k:coordinates", ns).text.split()
    lon, lat, alt = map(float, coords[0].split(","))
    assert (lat, lon) == pytest.approx((47.0, 8.0), abs=1e-9) and alt == pytest.approx(450.0)


def test_trajectory_out_without_an_origin_uses_the_default_and_says_so(tmp_path, capsys):
    from flatmpc.geo import DEFAULT_ORIGIN

    out = tmp_path / "o"
    assert main(["trajectory", str(SCENARIOS / "climb.toml"), "--out", str(out)]) == 0
    fc = json.loads((out / "reference.geojson").read_text())
    assert fc["properties"]["origin_source"] == "default"
    assert fc["properties"]["origin"] == DEFAULT_ORIGIN.as_dict()
    assert "default origin" in fc["properties"]["origin_note"]
    start = [f for f in fc["features"] if f["properties"]["kind"] == "start"][0]
    lon, lat, alt = start["geometry"]["coordinates"]
    assert (lat, lon) == pytest.approx((DEFAULT_ORIGIN.lat_deg, DEFAULT_ORIGIN.lon_deg), abs=1e-9)
    assert alt == pytest.approx(DEFAULT_ORIGIN.alt_m + 150.0)


def test_export_plan_writes_dense_waypoints_on_the_reference(tmp_path, capsys):
    from flatmpc.sim.metrics import path_distance
    from flatmpc.formats.missions import EXPORT_SPACING_M
    from flatmpc.planning.planner import plan

    toml = loop_toml(tmp_path)
    dense = tmp_path / "dense.plan"
    assert main(["trajectory", str(toml), "--export-plan", str(dense)]) == 0
    sc = load_scenario(toml)
    traj = plan(sc.mission, sc.limits, sc.planner).trajectory
    back = read_mission_file(dense)
    assert back.home == HOME and back.cruise_speed == pytest.approx(21.0, abs=0.05)
    pts = np.vstack([back.start, back.waypoints])
    legs = np.hypot(*np.diff(pts[:, :2], axis=0).T)
    assert legs.max() <= EXPORT_SPACING_M + 1e-6 and legs.min() > MERGE_RADIUS_M
    assert path_distance(traj, back.waypoints[:, :2]).max() < GEO_M
    # the mission's waypoints are among them, at their altitudes
    for w in sc.mission.waypoints:
        assert np.min(np.linalg.norm(back.waypoints - w, axis=1)) < GEO_M
    # and a scenario without an origin is exported at the default one, saying so
    assert main(["trajectory", str(SCENARIOS / "climb.toml"), "--export-plan", str(dense)]) == 0
    assert "the scenario has no origin: the plan is placed at the default origin" in capsys.readouterr().err


def test_the_example_toml_flies_the_example_plan():
    sc = load_scenario(SCENARIOS / "zurich-survey-6dof.toml")
    plan_sc = load_scenario(SCENARIOS / "zurich-survey.plan")
    assert sc.origin == plan_sc.origin and sc.simulation.plant == "6dof"
    assert sc.planner.cruise_speed == plan_sc.planner.cruise_speed == 22.0
    np.testing.assert_array_equal(sc.mission.waypoints, plan_sc.mission.waypoints)
    assert sc.warnings == plan_sc.warnings
