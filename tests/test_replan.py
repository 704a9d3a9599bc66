"""Online replanning: continuity across the switch, both plants, infeasible replans, moving targets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatmpc.planning.planner import plan
from flatmpc.sim.runner import references_from_meta, run_case
from flatmpc.settings.scenario import Event, PlannerSettings
from flatmpc.formats.scenario_file import load_scenario

SCENARIOS = __import__("pathlib").Path(__file__).resolve().parents[1] / "scenarios"


@pytest.fixture(scope="module")
def replan_turn():
    sc = load_scenario(SCENARIOS / "replan-turn.toml")
    return sc, plan(sc.mission, sc.limits, sc.planner).trajectory


def _check_switch(res, met, sc):
    refs = references_from_meta(res.meta)
    assert len(refs) == 2
    rec = res.meta["replan"]["records"][0]
    assert rec["ok"] and rec["plan_s"] < 1.0
    (_, old, _), (t_sw, new, tau_s) = refs
    # the new reference starts on the old one, with the same flags up to the third derivative
    np.testing.assert_allclose(new.flags(new.t0, 3)[:, 0], old.flags(tau_s, 3)[:, 0], atol=1e-8)
    # the recorded reference point does not jump at the switch
    k = int(np.searchsorted(res.t, t_sw))
    jump = np.hypot(*(res.x_ref[k, :2] - res.x_ref[k - 1, :2]))
    assert jump < 2 * 25.0 * res.Te
    # nor, much, does the wind-aware reference input: the new controller continues the
    # wind estimate (a fresh estimator flew the no-wind reference for its first step: a
    # 4 m/s, 0.065 rad jump here). What remains (0.35–0.55 m/s of airspeed) is the new
    # reference's own wind-feasible airspeed profile, planned from its start.
    used = res.extras["u_ref_used"]
    assert abs(used[k, 0] - used[k - 1, 0]) < 1.0 and abs(used[k, 1] - used[k - 1, 1]) < 0.02
    assert met.rate_violation_max == 0.0 and met.input_violation_max == 0.0
    assert met.completed, met.end
    assert met.max_waypoint_miss_m < 2.0


def test_replan_during_a_turn_under_wind_3dof(replan_turn):
    sc, traj = replan_turn
    tau = 28.0
    assert abs(traj.input(tau)[0, 1]) > 0.15          # the event falls in a turn
    res, met = run_case(sc, traj, "tracking")
    _check_switch(res, met, sc)
    # the new mission's last waypoint is reached
    assert np.hypot(*(res.y[-1, :2] - np.array([300.0, 300.0]))) < 50.0


def test_replan_during_a_turn_under_wind_6dof(replan_turn):
    import dataclasses

    sc, traj = replan_turn
    sc6 = sc.with_(simulation=dataclasses.replace(sc.simulation, plant="6dof"))
    res, met = run_case(sc6, traj, "tracking")
    _check_switch(res, met, sc6)


def test_infeasible_replan_keeps_the_reference_and_retries(replan_turn):
    sc, traj = replan_turn
    hairpin = Event(20.0, np.array([[520.0, 210.0, 150.0], [540.0, 180.0, 150.0], [520.0, 160.0, 150.0]]))
    good = Event(40.0, np.array([[0.0, -350.0, 150.0], [-350.0, 0.0, 150.0]]))
    sc2 = sc.with_(events=(hairpin, good), planner=PlannerSettings(detours=False))
    res, met = run_case(sc2, traj, "tracking")
    recs = res.meta["replan"]["records"]
    assert [r["ok"] for r in recs] == [False, True]
    assert recs[0]["reason"]
    assert math.isnan(recs[0]["t_switch"])
    assert met.completed and met.rate_violation_max == 0.0
    assert np.hypot(*(res.y[-1, :2] - np.array([-350.0, 0.0]))) < 50.0


def test_moving_target_is_reached():
    sc = load_scenario(SCENARIOS / "moving-target.toml")
    traj = plan(sc.mission, sc.limits, sc.planner).trajectory
    res, met = run_case(sc, traj, "tracking")
    recs = res.meta["replan"]["records"]
    assert sum(r["ok"] for r in recs) >= 3
    assert met.completed and met.rate_violation_max == 0.0
    # every switch continues the flight smoothly: the vehicle stays on the references
    # (a garbage wind estimate at a switch once put it 70 m ahead of its reference)
    assert met.path_error_max_m < 0.5 and met.tracking_error_rms_m < 0.5
    final_target = sc.moving_target.at(res.t[-1])
    # the target keeps moving during the last leg; it was aimed at less than one
    # replanning period before the end
    assert np.hypot(*(res.y[-1, :2] - final_target[:2])) < 50.0 + 3.0 * sc.moving_target.replan_period


@pytest.mark.parametrize("mode", ["path", "l1"])
def test_replan_works_for_the_path_following_modes(replan_turn, mode):
    sc, traj = replan_turn
    res, met = run_case(sc, traj, mode)
    assert len(references_from_meta(res.meta)) == 2
    assert met.completed and met.rate_violation_max == 0.0 and met.input_violation_max == 0.0
    assert np.hypot(*(res.y[-1, :2] - np.array([300.0, 300.0]))) < 50.0
