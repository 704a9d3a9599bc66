"""The 6-DOF plant in closed loop with the MPC designed on the 3-DOF model."""

from __future__ import annotations

import dataclasses

from flatmpc.sim.runner import run_case


def test_6dof_completes_the_paper_scenario_without_wind(paper_scenario, paper_trajectory):
    sc = paper_scenario.with_(simulation=dataclasses.replace(paper_scenario.simulation, plant="6dof"))
    res, met = run_case(sc, paper_trajectory, "tracking")
    assert res.meta["plant"] == "6dof"
    assert met.completed, met.end
    assert met.max_waypoint_miss_m < 2.0
    assert met.path_error_max_m < 3.0
    assert met.altitude_error_max_m < 3.0
    assert met.input_violation_max == 0.0 and met.rate_violation_max == 0.0
