"""A closed mission (a survey that returns home) started near home is flown from its
start: the global first search of (8.20) gives a near-tie to the earliest pass."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flatmpc.control.closest_point import ClosestPoint
from flatmpc.planning.planner import plan
from flatmpc.sim.runner import run_case
from flatmpc.formats.scenario_file import load_scenario

ZURICH = Path(__file__).parents[1] / "scenarios" / "zurich-survey.plan"


@pytest.fixture(scope="module")
def zurich():
    sc = load_scenario(str(ZURICH))
    return sc, plan(sc.mission, sc.limits, sc.planner).trajectory


def test_first_search_prefers_the_earliest_near_tie(zurich):
    _, tr = zurich
    assert np.hypot(*(tr.flat(tr.tf)[0] - tr.flat(tr.t0)[0])) < 1.0     # it returns home
    cp = ClosestPoint(tr)
    tau = cp.reset(np.array([0.0, 15.0]))        # 15 m from the start, 12.4 m from the return leg
    assert tau < tr.t0 + 1.0 and cp.distance == pytest.approx(15.0, abs=0.1)
    # a clear winner is still the global closest point: on the return leg, 2 m off it
    z = tr.flat(tr.tf - 20.0)[0]
    assert cp.reset(z + np.array([2.0, 0.0])) > tr.tf - 25.0
    # the later pass only steps (8.20) forward: the window search is unchanged
    assert cp.update(np.array([0.0, 15.0]), tr.tf - 5.0) >= tr.tf - 5.0


@pytest.mark.slow
def test_closed_mission_from_near_home_flies_every_waypoint(zurich):
    sc, tr = zurich
    _, m = run_case(sc, tr, "path", np.array([0.0, 15.0, 100.0]))
    assert m.completed and m.waypoints_skipped == 0
    assert m.max_waypoint_miss_m < 0.5
