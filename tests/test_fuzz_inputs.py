"""Property-based fuzzing of the scenario loader and the trajectory generator.

Any input must end in either a trajectory that passes verification or a typed error
(:class:`ScenarioError` / :class:`InfeasibleTrajectoryError`); never another exception,
never a silently violating trajectory. The number of cases run is printed at the end of
the session (see ``conftest.py``: ``FUZZ_COUNTS``).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from flatmpc.errors import DetourWarning, InfeasibleTrajectoryError, ScenarioError
from flatmpc.planning.planner import plan, verify
from flatmpc.formats.scenario_file import parse_scenario

from .conftest import FUZZ_COUNTS

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.floats(-1e4, 1e4),
    st.integers(-10, 10),
    st.booleans(),
    st.text(max_size=3),
    st.none(),
)
points = st.lists(st.one_of(st.lists(numbers, max_size=4),
                            st.tuples(st.floats(-1500, 1500), st.floats(-1500, 1500))),
                  max_size=6)


def maybe(strategy):
    return st.one_of(st.just(...), strategy)


@st.composite
def scenario_dicts(draw):
    mission = {}
    for key, strat in (("start", st.one_of(st.lists(numbers, max_size=4),
                                            st.just([0.0, 0.0, 150.0]))),
                       ("waypoints", points), ("start_heading", numbers),
                       ("start_airspeed", numbers), ("bogus", numbers)):
        v = draw(maybe(strat))
        if v is not ... and (key != "bogus" or draw(st.booleans()) and draw(st.booleans())):
            mission[key] = v
    data = {"mission": mission}
    if draw(st.booleans()):
        lim = {}
        for key in ("airspeed", "bank", "airspeed_rate", "bank_rate"):
            v = draw(maybe(st.lists(numbers, max_size=3) if key == "airspeed" else numbers))
            if v is not ...:
                lim[key] = v
        data["limits"] = lim
    if draw(st.booleans()):
        ctrl = {}
        for key in ("Te", "horizon", "Q", "R"):
            v = draw(maybe(numbers if key in ("Te", "horizon") else st.lists(numbers, max_size=4)))
            if v is not ...:
                ctrl[key] = v
        data["controller"] = ctrl
    if draw(st.booleans()):
        data["simulation"] = {"wind": draw(st.lists(numbers, max_size=3))}
    return data


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenario_dicts())
def test_scenario_loader_raises_only_scenario_errors(data):
    FUZZ_COUNTS["scenario files"] += 1
    try:
        sc = parse_scenario(data, "fuzz", "fuzz.toml")
    except ScenarioError as e:
        assert str(e).startswith("fuzz.toml: ")
        return
    assert np.all(np.isfinite(sc.mission.waypoints))
    assert sc.limits.airspeed_min <= sc.limits.airspeed_max


@st.composite
def missions(draw):
    n = draw(st.integers(1, 5))
    wps = [[draw(st.floats(-1500, 1500)), draw(st.floats(-1500, 1500))] for _ in range(n)]
    if draw(st.integers(0, 4)) == 0:   # sometimes a duplicate
        i = draw(st.integers(0, n - 1))
        wps.insert(i, list(wps[i]))
    data = {"mission": {"start": [0.0, 0.0, 150.0], "waypoints": wps}}
    if draw(st.booleans()):
        data["mission"]["start_heading"] = draw(st.floats(-math.pi, math.pi))
    if draw(st.booleans()):
        lo = draw(st.floats(10.0, 25.0))
        data["limits"] = {"airspeed": [lo, lo + draw(st.floats(0.0, 10.0))],
                          "bank": draw(st.floats(0.1, 0.7)),
                          "airspeed_rate": draw(st.floats(0.05, 1.0)),
                          "bank_rate": draw(st.floats(0.01, 0.2))}
    return data


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(missions())
# regressions found by this test: a stopping flat output (arc-length inverse), then a
# diverging time allocation whose tables would not fit in memory
@example({"mission": {"start": [0.0, 0.0, 150.0],
                      "waypoints": [[1.759, 9.7e-275], [9.81, 932.9562987837239],
                                    [9.1e-243, -1323.228096259633],
                                    [78.17287336848722, 181.82836787524525],
                                    [4.0e-138, 680.7977745618587]],
                      "start_heading": -0.8341744275447209},
          "limits": {"airspeed": [10.0, 20.0], "bank": 0.6315585506740755,
                     "airspeed_rate": 0.3333333333333333, "bank_rate": 0.01961836170322171}})
def test_trajectory_generator_verifies_or_raises_typed(data):
    FUZZ_COUNTS["missions"] += 1
    try:
        sc = parse_scenario(data, "fuzz", "fuzz.toml")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DetourWarning)
            p = plan(sc.mission, sc.limits, sc.planner)
    except (ScenarioError, InfeasibleTrajectoryError) as e:
        FUZZ_COUNTS["missions rejected (typed error)"] += 1
        assert str(e)
        return
    FUZZ_COUNTS["missions planned and verified"] += 1
    assert p.report.ok
    assert verify(p.trajectory, sc.limits, points_per_span=150).ok
