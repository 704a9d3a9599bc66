"""A reachable replan is accepted by every mode: the paper mission, 55 s in (its first half,
on the nearly straight leg after the second waypoint), replaced by three waypoints 500 m
apart roughly ahead of the vehicle (straight on, then 15° and 30° to the side), flown
without wind and under 5 m/s from the east on the 3-DOF plant.

The new waypoints are placed from the planned reference itself (its position and course at
the point the replan starts from, 1 s of look-ahead after the event), so they stay ahead of
the vehicle whatever time allocation the planner makes.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flatmpc.control.modes import MODE_NAMES
from flatmpc.sim.runner import replan_attempts, run_case
from flatmpc.settings.scenario import Event
from flatmpc.settings.wind import Wind

EVENT_S = 55.0        # time of the event [s], in the first half of the paper mission
LATENCY_S = 1.0       # the replanning controller's look-ahead (ReplanningController default)
SPACING_M = 500.0     # distance between the new waypoints [m]
TURNS_DEG = (0.0, 15.0, 30.0)   # course of each new leg relative to the vehicle's [deg]
ARRIVAL_M = 50.0      # the last new waypoint is reached within this distance [m]

WINDS = {"calm": Wind(), "5 m/s from the east": Wind.from_meteo(5.0, math.radians(90.0))}

def reachable_waypoints(trajectory, turns_deg=TURNS_DEG) -> np.ndarray:
    """Three waypoints ``SPACING_M`` apart from the reference at ``EVENT_S + LATENCY_S``,
    each leg turned by ``turns_deg`` from the vehicle's course."""
    tau = EVENT_S + LATENCY_S
    fl = trajectory.flags(tau, 1)[:, 0]                 # (position, velocity) of the flat output
    p, v = fl[0, :2], fl[1, :2]
    course = math.atan2(v[1], v[0])
    wps, q = [], p.copy()
    for turn in turns_deg:
        c = course + math.radians(turn)
        q = q + SPACING_M * np.array([math.cos(c), math.sin(c)])
        wps.append([q[0], q[1], trajectory.altitude])
    return np.array(wps)


@pytest.fixture(scope="module")
def paper_with_event(paper_scenario, paper_trajectory):
    wps = reachable_waypoints(paper_trajectory)
    return paper_scenario.with_(events=(Event(EVENT_S, wps),)), wps


@pytest.mark.slow
@pytest.mark.parametrize("wind", list(WINDS))
@pytest.mark.parametrize("mode", MODE_NAMES)
def test_a_reachable_replan_is_accepted_and_flown(paper_with_event, paper_trajectory, mode, wind):
    sc, wps = paper_with_event
    sim = dataclasses.replace(sc.simulation, plant="3dof", wind=WINDS[wind])
    res, met = run_case(sc.with_(simulation=sim), paper_trajectory, mode)
    attempts = replan_attempts(res.meta)
    assert attempts is not None and len(attempts) == 1
    (a,) = attempts
    assert a["ok"], f"replan at t={a['t']:.2f} s rejected: {a['reason']}"
    miss = float(np.hypot(*(res.y[-1, :2] - wps[-1, :2])))
    assert met.completed, f"not completed ({met.end}); {miss:.0f} m from the last new waypoint"
    assert miss < ARRIVAL_M


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["path", "tracking"])
def test_a_replan_into_a_box_turning_back_is_accepted(paper_scenario, paper_trajectory, mode):
    """Harder geometry: three 500 m legs at 90°, 180° and 270° from the course (the vehicle
    turns right three times and heads back), in 5 m/s of wind."""
    wps = reachable_waypoints(paper_trajectory, (90.0, 180.0, 270.0))
    sc = paper_scenario.with_(events=(Event(EVENT_S, wps),))
    sim = dataclasses.replace(sc.simulation, plant="3dof", wind=WINDS["5 m/s from the east"])
    res, met = run_case(sc.with_(simulation=sim), paper_trajectory, mode)
    (a,) = replan_attempts(res.meta)
    assert a["ok"], f"replan at t={a['t']:.2f} s rejected: {a['reason']}"
    assert met.completed, met.end
    assert float(np.hypot(*(res.y[-1, :2] - wps[-1, :2]))) < ARRIVAL_M
