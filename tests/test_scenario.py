"""Scenario files: the built-in paper scenario and precise errors for malformed files."""

from __future__ import annotations

import math
import textwrap

import numpy as np
import pytest

from flatmpc.errors import ScenarioError
from flatmpc.formats.scenario_file import builtin_names, load_scenario
from flatmpc.settings.wind import Wind, parse_wind

GOOD = """
[mission]
start = [0.0, 0.0, 150.0]
start_heading = 0.4
waypoints = [[500.0, 200.0, 150.0], [450.0, -250.0, 150.0]]
[limits]
airspeed = [18.0, 25.0]
bank = 0.43
airspeed_rate = 0.2
bank_rate = 0.04
[controller]
Te = 0.01
horizon = 7
Q = [100.0, 100.0, 0.1]
R = [1.0e6, 1.0e5]
"""


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def test_paper_scenario_has_the_chapter_data():
    sc = load_scenario("paper")
    assert "paper" in builtin_names()
    np.testing.assert_array_equal(sc.mission.start, [0.0, 0.0, 150.0])
    assert sc.mission.waypoints.shape == (8, 3) and np.all(sc.mission.waypoints[:, 2] == 150.0)
    np.testing.assert_array_equal(sc.mission.waypoints[0], [500.0, 200.0, 150.0])
    np.testing.assert_array_equal(sc.mission.waypoints[-1], [400.0, 0.0, 150.0])
    lim = sc.limits
    assert (lim.airspeed_min, lim.airspeed_max, lim.bank, lim.airspeed_rate, lim.bank_rate) == \
        (18.0, 25.0, 0.43, 0.2, 0.04)
    c = sc.controller
    assert (c.Te, c.R) == (0.01, (1e6, 1e5))
    # the position weighed along and across the path (the docs, "Robust flight"); the
    # chapter's Q on the north and east errors is paper-literal's
    assert (c.Q, c.Q_frame) == ((10.0, 300.0, 0.1), "path")
    lit = load_scenario("paper-literal").controller
    assert (lit.Q, lit.Q_frame) == ((100.0, 100.0, 0.1), "world")
    # the chapter's instantaneous model: no turn delay, no gust lag, no lead
    assert (lit.turn_gain, lit.response_delay_s, lit.gust_lag_s) == (1.0, 0.0, 0.0)
    assert (c.response_delay_s, c.gust_lag_s) == ("identify", "identify")
    # the horizon is flatmpc's (9 s, the docs, "Robust flight"), the chapter's N_p = 7 in paper-literal
    assert c.horizon == 20 and sum(c.stage_dts) == pytest.approx(9.0)
    np.testing.assert_array_equal(sc.simulation.path_start, [-30.0, -800.0, 150.0])


def test_a_good_file_loads(tmp_path):
    sc = load_scenario(write(tmp_path, GOOD))
    assert sc.name == "s" and sc.mission.start_heading == 0.4


@pytest.mark.parametrize("change, match", [
    (("[limits]", "[limitz]"), r"unknown key 'limitz'"),
    (("bank = 0.43", "bnak = 0.43"), r"\[limits\]: unknown key 'bnak'"),
    (("bank = 0.43", 'bank = "wide"'), r"limits.bank: expected a finite number, got 'wide'"),
    (("airspeed = [18.0, 25.0]", "airspeed = [25.0, 18.0]"), r"min <= max"),
    (("airspeed = [18.0, 25.0]", "airspeed = [18.0]"), r"limits.airspeed: expected a list of 2"),
    (("bank_rate = 0.04", "bank_rate = -0.04"), r"limits.bank_rate: expected > 0"),
    (("Te = 0.01", "Te = 0.0"), r"controller.Te: expected a value > 0.0"),
    (("horizon = 7", "horizon = 0"), r"controller.horizon: expected an integer >= 1"),
    (("horizon = 7", "horizon = 7.5"), r"controller.horizon: expected an integer"),
    (("R = [1.0e6, 1.0e5]", "R = [1.0e6, 0.0]"),
     r"controller.R: expected weights > 0 .*, got \[1000000.0, 0.0\]"),
    (("[controller]", "[controller]\nrate_weight = [-1.0, 0.0]"),
     r"controller.rate_weight: expected weights >= 0, got \[-1.0, 0.0\]"),
    (("start = [0.0, 0.0, 150.0]", "start = [0.0, nan, 150.0]"), r"mission.start\[1\]: expected a finite"),
    (("start = [0.0, 0.0, 150.0]", "start = [0.0, inf, 150.0]"), r"mission.start\[1\]"),
    (("waypoints = [[500.0, 200.0, 150.0], [450.0, -250.0, 150.0]]", "waypoints = []"),
     r"at least one waypoint"),
    (("waypoints = [[500.0, 200.0, 150.0], [450.0, -250.0, 150.0]]", "waypoints = [[1.0]]"),
     r"mission.waypoints\[0\]: expected a list of 2 or 3"),
    (("start = [0.0, 0.0, 150.0]\n", ""), r"mission.start: missing key"),
    (("[controller]", "[controller]\nwind_model = 1"), r"controller.wind_model: expected true or false"),
    (("[controller]", '[controller]\nreference_input = "foh"'),
     r"controller.reference_input: expected 'linear' or 'hold', got 'foh'"),
    (("[controller]", '[controller]\nrate_penalty = "relative"'),
     r"controller.rate_penalty: expected 'deviation' or 'absolute', got 'relative'"),
])
def test_malformed_files_name_file_key_and_expectation(tmp_path, change, match):
    p = write(tmp_path, GOOD.replace(*change), "bad.toml")
    with pytest.raises(ScenarioError, match=match) as ei:
        load_scenario(p)
    assert "bad.toml" in str(ei.value)


def test_not_toml_and_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(write(tmp_path, "[mission\nstart = 1", "x.toml"))
    with pytest.raises(ScenarioError, match="no such file, and not a built-in"):
        load_scenario("no-such-scenario")
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "missing.toml")


def test_wind_faster_than_minimum_airspeed_is_rejected(tmp_path):
    p = write(tmp_path, GOOD + "\n[simulation]\nwind = [0.0, -19.0]\n")
    with pytest.raises(ScenarioError, match="below the minimum airspeed"):
        load_scenario(p)


def test_wind_from_meteorological_direction(tmp_path):
    sc = load_scenario(write(tmp_path, GOOD + "\n[simulation]\nwind_speed = 5.0\nwind_from_deg = 90.0\n"))
    np.testing.assert_allclose(sc.simulation.wind.vector, [0.0, -5.0], atol=1e-12)


def test_wind_conventions():
    w = Wind.from_meteo(5.0, math.pi / 2)        # from the east: blows toward the west
    np.testing.assert_allclose(w.vector, [0.0, -5.0], atol=1e-12)
    assert abs(w.from_deg - 90.0) < 1e-9 and "from 090" in w.label()
    np.testing.assert_allclose(parse_wind("5@90").vector, [0.0, -5.0], atol=1e-12)
    np.testing.assert_allclose(parse_wind("1.5,-2").vector, [1.5, -2.0])
    for bad in ("5", "a,b", "5@x", "1,2,3", "nan,0"):
        with pytest.raises(ScenarioError, match="--wind|wind"):
            parse_wind(bad)


def test_a_directory_named_like_a_builtin_does_not_hide_it(tmp_path, monkeypatch):
    """``flatmpc simulate paper`` run where an output directory ``paper/`` exists: the
    built-in, not "cannot read the scenario file (Is a directory)"."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "paper").mkdir()
    (tmp_path / "results").mkdir()
    assert load_scenario("paper").name == "paper"
    with pytest.raises(ScenarioError, match="'results': is a directory"):
        load_scenario("results")
