"""JSBSim aircraft as plants: loading, the autopilot designed from the model, its inner
loops, JSBSim's atmosphere, the envelope checks, and short missions against L1."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

jsbsim = pytest.importorskip("jsbsim", reason="jsbsim is not installed (pip install 'flatmpc[jsbsim]')")

import flatmpc as fm  # noqa: E402
from flatmpc.errors import ScenarioError  # noqa: E402
from flatmpc.formats.scenario_file import load_scenario  # noqa: E402
from flatmpc.settings.scenario import SimulationSettings  # noqa: E402
from flatmpc.settings.wind import Wind  # noqa: E402
from flatmpc.sim.jsbsim import (Aircraft, JSBSimPlant, check_envelope,  # noqa: E402
                                design_autopilot)
from flatmpc.sim.jsbsim import design as design_mod  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
C172 = ROOT / "scenarios" / "c172p.toml"


def test_unknown_aircraft_is_refused_with_close_names():
    with pytest.raises(ScenarioError, match=r"simulation.aircraft: 'c172' .*did you mean .*c172p"):
        Aircraft.resolve("c172")


def test_folder_without_its_model_is_refused(tmp_path):
    (tmp_path / "mine").mkdir()
    with pytest.raises(ScenarioError, match=r"has no mine.xml"):
        Aircraft.resolve(tmp_path / "mine")


def test_a_users_aircraft_folder_loads_and_trims(tmp_path):
    src = Path(jsbsim.get_default_root_dir()) / "aircraft" / "c172p"
    dst = tmp_path / "mycessna"
    shutil.copytree(src, dst)
    (dst / "c172p.xml").rename(dst / "mycessna.xml")
    ac = Aircraft.resolve(dst)
    assert ac.folder == str(dst.resolve()) and ac.name == "mycessna"
    d = design_autopilot(ac, 40.0, 300.0)
    assert d.trimmed
    assert 0.3 < d.trim.throttle < 1.0


def test_design_reads_the_model():
    d = design_autopilot("c172p", 40.0, 300.0)
    c, g = d.coefficients, d.gains
    assert d.trimmed
    # aileron rolls right, elevator pitches nose down, throttle speeds up (JSBSim's signs)
    assert c.a_phi2 > 0 and c.a_theta3 < 0 and c.a_V2 > 0
    assert c.a_phi1 > 0 and c.a_theta2 > 0           # damped roll, stable short period
    # full aileron at the design's bank error, full elevator at its pitch error
    assert g.kp_phi == pytest.approx(1.0 / math.radians(15.0), rel=1e-9)
    assert abs(g.kp_theta) == pytest.approx(1.0 / math.radians(10.0), rel=1e-9)
    assert g.kd_phi >= 0.0 and g.kp_h > 0 and g.ki_V > 0
    assert g.k_r > 0                                  # the c172p's rudder yaws left: δr ∝ +r
    text = d.summary()
    assert "JSBSim trim" in text and "bandwidth" in text and "turn check" in text
    # the design's turn check passed: the altitude loop does not ring in a turn
    sep, dh, dv = d.turn_check[-1]
    assert dh <= design_mod.TURN_CHECK_ALTITUDE_M and dv <= design_mod.TURN_CHECK_AIRSPEED_MPS
    assert design_autopilot("c172p", 40.0, 300.0) is d   # cached


def test_an_altitude_loop_that_rings_in_a_turn_is_made_slower():
    # the J3Cub's short-period coefficients overstate its pitch authority: at a separation
    # of 8 its altitude swings by metres in a turn, and the check slows the loop
    d = design_autopilot("J3Cub", 26.0, 300.0)
    first, last = d.turn_check[0], d.turn_check[-1]
    assert first[0] == 8.0 and first[1] > design_mod.TURN_CHECK_ALTITUDE_M
    assert last[0] > 8.0 and last[1] <= design_mod.TURN_CHECK_ALTITUDE_M
    assert d.design.altitude_separation == last[0]


def test_settling_replaces_a_failed_trim(monkeypatch):
    trimmed = design_autopilot("c172p", 42.0, 400.0).trim
    monkeypatch.setattr(design_mod, "trim", lambda *a, **k: None)
    monkeypatch.setattr(design_mod, "_CACHE", {})
    d = design_autopilot("c172p", 42.0, 400.0)
    assert not d.trimmed and "settled" in d.summary()
    # the settled controls are the trim's, found by flying
    assert d.trim.throttle == pytest.approx(trimmed.throttle, abs=0.05)
    assert d.trim.theta == pytest.approx(trimmed.theta, abs=math.radians(1.0))


def _plant(**kw):
    kw.setdefault("airspeed", (32.0, 48.0))
    kw.setdefault("bank", 0.52)
    return JSBSimPlant("c172p", **kw)


def test_holds_bank_and_airspeed_steps_and_altitude():
    p = _plant()
    p.reset(np.array([100.0, -50.0, 300.0]), 0.3, 40.0)
    y0 = p.output()
    assert y0[0] == pytest.approx(100.0) and y0[1] == pytest.approx(-50.0)
    assert y0[2] == pytest.approx(0.3, abs=1e-6) and y0[4] == pytest.approx(40.0, abs=1e-3)
    for _ in range(1000):                       # 10 s at 20 deg of bank
        p.step(np.array([40.0, math.radians(20.0)]), 0.01)
    y = p.output()
    assert p.status == "ok"
    assert y[5] == pytest.approx(math.radians(20.0), abs=math.radians(1.5))
    assert abs(y[3] - 300.0) < 3.0
    assert y[2] > 0.3 + 0.5                     # turned right, heading unwrapped
    for _ in range(1500):                       # 15 s wings level at 45 m/s
        p.step(np.array([45.0, 0.0]), 0.01)
    y = p.output()
    assert y[4] == pytest.approx(45.0, abs=1.0)
    assert abs(y[5]) < math.radians(1.5) and abs(y[3] - 300.0) < 3.0


def test_wind_starts_at_the_trim_airspeed_and_drifts_the_track():
    p = _plant(wind=Wind(0.0, 8.0))             # 8 m/s toward the east
    p.reset(np.array([0.0, 0.0, 300.0]), 0.0, 40.0)
    for _ in range(500):
        p.step(np.array([40.0, 0.0]), 0.01)
    y = p.output()
    assert y[4] == pytest.approx(40.0, abs=0.5)
    assert y[1] == pytest.approx(5.0 * 8.0, abs=2.0)      # drifted 40 m east in 5 s
    assert abs(y[2]) < math.radians(1.0)                   # heading of the air velocity


def _gusty(seed):
    p = _plant(gusts="moderate", seed=seed)
    p.reset(np.array([0.0, 0.0, 300.0]), 0.0, 40.0)
    out = []
    for _ in range(300):
        p.step(np.array([40.0, 0.0]), 0.01)
        out.append(p.output())
    return np.array(out)


def test_turbulence_is_seeded_and_reproducible():
    a, b, c = _gusty(1), _gusty(1), _gusty(2)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    assert np.ptp(a[:, 4]) > 0.2                # the airspeed feels the gusts


def test_envelope_refuses_what_the_aircraft_cannot_fly():
    with pytest.raises(ScenarioError, match=r"limits.airspeed_min = 15 m/s .*raise airspeed_min"):
        check_envelope("c172p", (15.0, 45.0), math.radians(30.0), 300.0)
    with pytest.raises(ScenarioError, match=r"limits.airspeed_max = 90 m/s.*lower airspeed_max"):
        check_envelope("c172p", (32.0, 90.0), math.radians(30.0), 300.0)
    check_envelope("c172p", (32.0, 48.0), math.radians(30.0), 300.0)


def test_a_climb_the_aircraft_cannot_hold_is_refused():
    from flatmpc.sim.jsbsim.envelope import check_vertical

    # at 25 m/s the J3Cub trims in a 2 m/s climb, not in a 4 m/s one; in a 1 m/s descent,
    # not in a 2 m/s one
    check_vertical("J3Cub", 25.0, 300.0, climb=1.5, sink=1.0)
    with pytest.raises(ScenarioError, match=r"limits.sink_rate: .* sink of 2.0 m/s"):
        check_vertical("J3Cub", 25.0, 300.0, climb=0.0, sink=2.0)
    with pytest.raises(ScenarioError, match=r"limits.climb_rate: the reference needs a climb of "
                                            r"4.0 m/s; J3Cub holds at most [12]\.\d m/s"):
        check_vertical("J3Cub", 25.0, 300.0, climb=4.0, sink=0.0)


def test_a_bank_rate_beyond_the_ailerons_is_refused_before_the_flight():
    # full aileron rolls the c172p at 0.9 rad/s at 40 m/s (a_phi2 / a_phi1 of its model)
    p = _plant(bank_rate=0.6)
    p.reset(np.array([0.0, 0.0, 300.0]), 0.0, 40.0)
    with pytest.raises(ScenarioError, match=r"limits.bank_rate = 1.5 rad/s: c172p rolls at most "
                                            r"0.9\d rad/s at full aileron"):
        _plant(bank_rate=1.5).reset(np.array([0.0, 0.0, 300.0]), 0.0, 40.0)


def test_a_mission_too_slow_for_the_aircraft_is_refused_before_the_flight():
    sc = load_scenario(C172)
    sc = dataclasses.replace(sc, limits=dataclasses.replace(sc.limits, airspeed_min=18.0,
                                                            airspeed_max=25.0))
    traj = fm.plan_scenario(sc)
    with pytest.raises(ScenarioError, match="airspeed_min"):
        fm.run_case(sc, traj, "path")


def test_the_plant_is_in_the_top_level_namespace():
    assert fm.JSBSimPlant is JSBSimPlant


def test_an_aircraft_with_another_plant_is_refused():
    from flatmpc.cli import main

    assert main(["simulate", "paper", "--aircraft", "J3Cub", "--plant", "6dof"]) == 2


def test_settings_know_the_jsbsim_plant():
    assert SimulationSettings(plant="jsbsim", aircraft="J3Cub").aircraft == "J3Cub"
    with pytest.raises(ScenarioError, match="simulation.plant: expected one of 3dof, 6dof, jsbsim"):
        SimulationSettings(plant="jsb")
    with pytest.raises(ScenarioError, match="simulation.aircraft"):
        SimulationSettings(plant="jsbsim", aircraft="")


@pytest.mark.slow
def test_short_mission_in_wind_path_mode_beats_l1():
    sc = load_scenario(C172)
    sc = dataclasses.replace(sc, simulation=dataclasses.replace(
        sc.simulation, wind=Wind.from_meteo(8.0, math.radians(225.0))))
    traj = fm.plan_scenario(sc)
    _, m_path = fm.run_case(sc, traj, "path")
    _, m_l1 = fm.run_case(sc, traj, "l1")
    assert m_path.completed and m_l1.completed
    assert m_path.path_error_rms_m < 1.0
    assert m_path.path_error_rms_m <= m_l1.path_error_rms_m


def test_cli_simulate_json_is_clean_and_reports_the_autopilot(tmp_path):
    out = subprocess.run([sys.executable, "-m", "flatmpc.cli", "simulate", str(C172), "--mode", "l1",
                          "--json"], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)                  # JSBSim's banner is not on stdout
    assert d["plant"] == "jsbsim" and d["aircraft"] == "c172p" and d["completed"]
    assert any("roll:" in line for line in d["autopilot"])
    assert "flatmpc simulate:   roll:" in out.stderr


def test_sweep_and_paper_take_the_jsbsim_plant(tmp_path):
    from flatmpc.cli import main

    # a sweep over two winds on the c172p, both flights completed
    rc = main(["sweep", str(C172), "--modes", "path", "--plant", "jsbsim", "--wind-speed", "0,6",
               "--wind-from", "90", "--duration", "60", "--workers", "0", "--no-report",
               "--out", str(tmp_path / "sw")])
    assert rc == 0
    rows = (tmp_path / "sw" / "runs.csv").read_text().splitlines()
    assert len(rows) == 3 and all(",jsbsim," in r for r in rows[1:])
    # the paper command names the plants it knows
    from flatmpc.commands import paper

    args = argparse.Namespace(plants="jsb", workers=None, out=str(tmp_path / "p"),
                              no_literal=True, aircraft="J3Cub")
    with pytest.raises(ScenarioError, match="3dof, 6dof, jsbsim"):
        paper.run(args)


def test_the_trim_command_prints_a_jsbsim_aircraft_design(capsys):
    from flatmpc.cli import main

    assert main(["trim", "--aircraft", "c172p", "--airspeed", "40", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["aircraft"] == "c172p" and d["trimmed"] and 0.3 < d["trim"]["throttle"] < 1.0
    assert d["gains"]["kp_phi"] > 0 and d["turn_check"]
    assert main(["trim", "--aircraft", "c172p", "--airspeed", "40"]) == 0
    assert "roll:" in capsys.readouterr().out
