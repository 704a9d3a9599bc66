"""Mission files as the autopilots and their tools read them: the variants pymavlink,
QGroundControl and MAVSDK accept, ArduPilot's item semantics, and the guards against a
misread mission."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flatmpc.errors import ScenarioError
from flatmpc.formats.missions import (MAX_UNROLLED_ITEMS, command_name, parse_plan, parse_wpl,
                                      read_mission_file)
from flatmpc.geo import Origin, to_geodetic

HOME = Origin(47.0, 8.0, 400.0)


def ll(n, e):
    la, lo, _ = to_geodetic(HOME, n, e, 0.0)
    return float(la), float(lo)


def row(i, cmd, n=None, e=None, alt=50.0, frame=3, p=(0, 0, 0, 0)):
    lat, lon = (0.0, 0.0) if n is None else ll(n, e)
    return "\t".join(str(v) for v in (i, 0, frame, cmd, *p, f"{lat:.9f}", f"{lon:.9f}", alt, 1))


def wpl(*rows, header="QGC WPL 110"):
    home = "\t".join(str(v) for v in (0, 1, 0, 16, 0, 0, 0, 0, HOME.lat_deg, HOME.lon_deg,
                                      HOME.alt_m, 1))
    return "\n".join([header, home, *rows]) + "\n"


def item(cmd, n=None, e=None, alt=50.0, frame=3, **extra):
    lat, lon = (0.0, 0.0) if n is None else ll(n, e)
    return {"type": "SimpleItem", "command": cmd, "frame": frame, "autoContinue": True,
            "params": [0, 0, 0, None, lat, lon, alt], **extra}


def plan(items):
    return {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
            "mission": {"plannedHomePosition": [HOME.lat_deg, HOME.lon_deg, HOME.alt_m],
                        "items": items}}


LOOP = [(600.0, 0.0), (600.0, 600.0), (0.0, 600.0)]


# --------------------------------------------------------------------------- WPL variants
def test_wpl_comments_and_blank_lines_are_skipped_as_pymavlink_does():
    text = wpl("# survey of the north field", "", row(1, 16, *LOOP[0]), "   ",
               "# second leg", row(2, 16, *LOOP[1]))
    mf = parse_wpl(text, "c.waypoints")
    np.testing.assert_allclose(mf.waypoints[:, :2], LOOP[:2], atol=1e-3)
    assert mf.notes == ()


def test_wpl_non_sequential_indices_are_renumbered_and_said():
    mf = parse_wpl(wpl(row(1, 16, *LOOP[0]), row(5, 16, *LOOP[1]), row(6, 16, *LOOP[2])),
                   "r.waypoints")
    assert len(mf.waypoints) == 3
    assert mf.labels == ("row 1", "row 2", "row 3")
    assert "items renumbered in file order" in mf.warning()
    assert "line 4 (index 5, read as row 2)" in mf.warning()


# --------------------------------------------------------------------------- .plan variants
def test_plan_comments_are_accepted_outside_strings(tmp_path):
    body = json.dumps(plan([item(16, *LOOP[0]), item(16, *LOOP[1])]), indent=1)
    body = body.replace('"groundStation"', '// a comment\n "groundStation"', 1)
    body = body.replace('"version"', '/* block\n comment */ "version"', 1)
    body = body.replace('"QGroundControl"', '"QGround//Control"', 1)   # "//" inside a string
    path = tmp_path / "commented.plan"
    path.write_text(body)
    mf = read_mission_file(path)
    np.testing.assert_allclose(mf.waypoints[:, :2], LOOP[:2], atol=1e-3)


def test_qgc_terrain_altitude_mode_with_a_null_altitude_is_flown_relative():
    """AltitudeMode 3 ('calculated above terrain') leaves params[6] null where QGC had no
    terrain data: its Altitude is taken as relative to home, and said."""
    items = [item(16, *LOOP[0], alt=None, frame=0, AltitudeMode=3, Altitude=60,
                  AMSLAltAboveTerrain=None),
             item(16, *LOOP[1], alt=None, frame=0, AltitudeMode=2, Altitude=470),
             item(16, *LOOP[2], alt=None, frame=3, AltitudeMode=1, Altitude=80)]
    mf = parse_plan(plan(items), "t.plan")
    np.testing.assert_allclose(mf.waypoints[:, 2], [60.0, 70.0, 80.0])
    assert "AltitudeMode 3/4" in mf.warning() and "mission.items[0]" in mf.warning()


def test_a_plan_without_a_mission_says_so_in_words():
    with pytest.raises(ScenarioError) as ei:
        parse_plan({"fileType": "Plan", "version": 1}, "empty.plan")
    msg = str(ei.value)
    assert msg == "empty.plan: the plan has no mission (no 'mission' object): nothing to fly"
    with pytest.raises(ScenarioError, match=r"params\[6\]: expected an altitude, got null"):
        parse_plan(plan([item(16, *LOOP[0], alt=None)]), "n.plan")


# --------------------------------------------------------------------------- semantics
def test_zero_zero_is_here_not_the_gulf_of_guinea():
    """ArduPilot flies a navigation item at 0°, 0° where the vehicle is."""
    mf = parse_wpl(wpl(row(1, 16, *LOOP[0]), row(2, 19, None, None, alt=90),
                       row(3, 16, *LOOP[1])), "z.waypoints")
    assert np.abs(mf.waypoints[:, :2]).max() < 1000.0
    np.testing.assert_allclose(mf.waypoints[0], [600.0, 0.0, 90.0], atol=1e-3)
    assert "items at 0°, 0° flown at the point before" in mf.warning()


def test_far_and_antipodal_waypoints_are_refused_naming_the_row():
    far = "\t".join(str(v) for v in (2, 0, 3, 16, 0, 0, 0, 0, 49.0, 8.0, 50, 1))
    with pytest.raises(ScenarioError, match=r"f.waypoints: row 2: the waypoint at 49.000000°, "
                                            r"8.000000° is 222 km from home"):
        parse_wpl(wpl(row(1, 16, *LOOP[0]), far), "f.waypoints")
    anti = "\t".join(str(v) for v in (1, 0, 3, 16, 0, 0, 0, 0, -47.0, -172.0, 50, 1))
    with pytest.raises(ScenarioError, match=r"row 1: .* 20015 km from home"):
        parse_wpl(wpl(anti), "a.waypoints")


def test_waypoints_below_home_are_said():
    mf = parse_wpl(wpl(row(1, 16, *LOOP[0], alt=100, frame=0), row(2, 16, *LOOP[1])),
                   "b.waypoints")
    assert "waypoints below the home altitude: row 1 at -300 m" in mf.warning()


def test_vtol_items_read_as_takeoff_and_land_and_land_start_is_a_marker():
    """A VTOL takeoff climbs where the vehicle stands: its position fields (ArduPilot's
    own test missions leave garbage there) are not read."""
    mf = parse_wpl(wpl(row(1, 84, 9e6, 3e6, alt=40), row(2, 16, *LOOP[0]),
                       row(3, 189), row(4, 16, *LOOP[1]), row(5, 85, *LOOP[2], alt=0)),
                   "v.waypoints")
    assert mf.start[2] == pytest.approx(40.0)
    np.testing.assert_allclose(mf.waypoints[:, :2], LOOP, atol=1e-3)
    assert mf.waypoints[-1, 2] == pytest.approx(0.0)
    assert mf.notes == ()           # nothing left out: DO_LAND_START marks, flies nothing


def test_do_jump_is_unrolled_with_its_repeat_count():
    rows = [row(1, 16, *LOOP[0]), row(2, 16, *LOOP[1]), row(3, 16, *LOOP[2]),
            row(4, 177, p=(1, 2, 0, 0)), row(5, 16, 300.0, 300.0)]
    mf = parse_wpl(wpl(*rows), "j.waypoints")
    assert len(mf.waypoints) == 3 * 3 + 1
    np.testing.assert_allclose(mf.waypoints[3:6, :2], LOOP, atol=1e-3)
    assert mf.labels[3] == "row 1 (pass 2)" and mf.labels[-1] == "row 5"
    with pytest.raises(ScenarioError, match=r"row 2: DO_JUMP \(177\) to item 9: no such item"):
        parse_wpl(wpl(row(1, 16, *LOOP[0]), row(2, 177, p=(9, 1, 0, 0))), "k.waypoints")


def test_a_jump_forever_flies_its_loop_twice_and_a_long_one_is_cut():
    rows = [row(1, 16, *LOOP[0]), row(2, 16, *LOOP[1]), row(3, 177, p=(1, -1, 0, 0)),
            row(4, 16, *LOOP[2])]
    mf = parse_wpl(wpl(*rows), "forever.waypoints")
    assert len(mf.waypoints) == 2 * 2 + 1
    assert "DO_JUMP repeated forever: its loop flown twice: DO_JUMP (177) at row 3" in mf.warning()
    rows = [row(1, 16, *LOOP[0]), row(2, 16, *LOOP[1]), row(3, 177, p=(1, 10_000, 0, 0))]
    mf = parse_wpl(wpl(*rows), "long.waypoints")
    assert len(mf.waypoints) == MAX_UNROLLED_ITEMS
    assert f"DO_JUMP unrolled to {MAX_UNROLLED_ITEMS} items" in mf.warning()


def test_arc_waypoint_is_flown_to_its_end_and_commands_have_mavlink_names():
    mf = parse_wpl(wpl(row(1, 16, *LOOP[0]), row(2, 36, *LOOP[1]), row(3, 116)),
                   "arc.waypoints")
    np.testing.assert_allclose(mf.waypoints[:, :2], LOOP[:2], atol=1e-3)
    assert command_name(36) == "NAV_ARC_WAYPOINT"
    assert command_name(84) == "NAV_VTOL_TAKEOFF"
    assert "MAV_CMD 116 at row 3" in mf.warning()
    assert "command (" not in mf.warning()


# --------------------------------------------------------------------------- corpus
DATA = __import__("pathlib").Path(__file__).resolve().parent / "data"

#: tests/data/: files written to the formats' documentation, with what each must give:
#: (waypoints, start altitude, phrases of the warning).
CORPUS = {
    "circuit-jump.waypoints": (11, 60.0, ("ArduPilot's 'here'", "(pass 3)")),
    "renumbered.waypoints": (4, 100.0, ("items renumbered in file order",)),
    # its NAV_LOITER_TO_ALT flown as a circle of 7 points (one turn, six a turn)
    "terrain-commented.plan": (10, 50.0, ("AltitudeMode 3/4",)),
}


@pytest.mark.parametrize("name", sorted(CORPUS))
def test_the_corpus_loads_as_its_formats_say(name):
    from flatmpc.formats.scenario_file import load_scenario

    n, start_alt, phrases = CORPUS[name]
    sc = load_scenario(str(DATA / name))
    assert len(sc.mission.waypoints) == n
    assert sc.mission.start[2] == pytest.approx(start_alt)
    assert len(sc.warnings) == 1 and sc.warnings[0].startswith(f"{name}: ")
    for ph in phrases:
        assert ph in sc.warnings[0]


def test_the_corpus_is_all_tested():
    assert sorted(p.name for p in DATA.iterdir()) == sorted(CORPUS)


def test_the_planners_refusals_name_the_files_items(tmp_path):
    """A climb the leg cannot hold is named by the file's rows, not by a merged, 0-based
    index; a mission without a file keeps "waypoint k"."""
    import flatmpc as fm

    path = tmp_path / "steep.waypoints"
    path.write_text(wpl("# a 300 m climb over 300 m", row(1, 16, *LOOP[0], alt=100),
                        row(2, 16, 600.0, 300.0, alt=400), row(3, 16, *LOOP[2], alt=400)))
    sc = fm.load_scenario(str(path))
    assert sc.mission.labels == ("row 1", "row 2", "row 3")
    refuse = fm.PlannerSettings(detours=False)
    with pytest.raises(fm.InfeasibleTrajectoryError, match=r"from row 1 to row 2 needs"):
        fm.plan_scenario(sc.with_(planner=refuse))
    bare = fm.Mission(sc.mission.start, sc.mission.waypoints)
    with pytest.raises(fm.InfeasibleTrajectoryError, match=r"from waypoint 0 to waypoint 1 needs"):
        fm.plan(bare, settings=refuse)
    # with its detours (the default) the climb is flown on a helix, named by the rows
    with pytest.warns(fm.DetourWarning, match=r"between row 1 and row 2: a helix"):
        fm.plan_scenario(sc)
    with pytest.raises(ScenarioError, match="mission.labels: expected 3 names"):
        fm.Mission(sc.mission.start, sc.mission.waypoints, labels=("row 1",))
