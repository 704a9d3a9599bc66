"""Closed loop: the tracking MPC on the 3-DOF plant (simulate-and-compare, physics checks)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.interpolate import make_interp_spline

from flatmpc.errors import ScenarioError
from flatmpc.settings.limits import Limits
from flatmpc.sim.metrics import compute_metrics, path_distance
from flatmpc.control.mpc import TrackingMPC
from flatmpc.sim.plant import UAV3DOFPlant
from flatmpc.settings.controller import ControllerSettings
from flatmpc.sim.loop import SimResult, simulate
from flatmpc.planning.trajectory import Trajectory
from flatmpc.settings.wind import Wind
from tests._model import on_3dof

LIMITS = Limits()
#: The chapter's literal problem (8.18)–(8.19): Np = 7 at Te, no terminal cost, no wind model.
LITERAL = ControllerSettings(prediction_dt=0.01, terminal="none", wind_model=False,
                             wind_reference=False, timing="nominal", affine="cell",
                             discretization="euler", model="single", rate_weight=(0.0, 0.0))


def sine_reference(duration: float = 40.0, v: float = 20.0, amp: float = 80.0,
                   om: float = 0.1) -> Trajectory:
    """Degree-5 spline through ``(v t, amp sin(om t))``: gentle turns both ways."""
    t = np.linspace(0.0, duration, int(duration) + 1)
    z = np.column_stack([v * t, amp * np.sin(om * t)])
    bc0 = [(1, [v, amp * om]), (2, [0.0, 0.0])]
    bc1 = [(1, [v, amp * om * np.cos(om * duration)]), (2, [0.0, -amp * om**2 * np.sin(om * duration)])]
    return Trajectory(make_interp_spline(t, z, k=5, bc_type=(bc0, bc1)), altitude=120.0)


def plant(wind: Wind = Wind()) -> UAV3DOFPlant:
    return UAV3DOFPlant(wind=wind, airspeed=(LIMITS.airspeed_min, LIMITS.airspeed_max), bank=LIMITS.bank)


def fly(traj, settings=None, wind=Wind(), known=False, **kw):
    ctrl = TrackingMPC(traj, LIMITS, on_3dof(settings), wind=wind if known else None)
    res = simulate(traj, ctrl, plant(wind), (settings or ControllerSettings()).Te, **kw)
    return res, compute_metrics(res, traj, LIMITS), ctrl


@pytest.fixture(scope="module")
def short_ref() -> Trajectory:
    return sine_reference()


def test_default_controller_follows_a_short_reference(short_ref):
    res, m, _ = fly(short_ref)
    assert m.completed and res.end == "end of reference"
    assert m.path_error_max_m < 0.5
    assert m.tracking_error_rms_m < 0.5
    assert m.input_violation_max == 0.0 and m.rate_violation_max == 0.0
    assert m.solver_failures == 0
    assert res.steps == int(round(short_ref.duration / 0.01)) + 1
    np.testing.assert_allclose(res.tau, res.t)              # no wind: the nominal timing
    assert res.y[:, 3].min() == res.y[:, 3].max() == 120.0  # altitude carried along


def test_literal_settings_reproduce_the_chapter_without_wind(short_ref):
    _, m, _ = fly(short_ref, LITERAL)
    assert m.completed
    assert m.path_error_max_m < 0.2
    assert m.rate_violation_max == 0.0 and m.input_violation_max == 0.0


def test_wind_model_and_estimate_keep_the_path_under_a_crosswind(short_ref):
    wind = Wind(0.0, -4.0)                                  # from the east, across the path
    res, m, ctrl = fly(short_ref, wind=wind)
    assert m.completed
    assert m.path_error_rms_m < 5.0
    assert m.rate_violation_max == 0.0 and m.input_violation_max == 0.0
    np.testing.assert_allclose(res.extras["wind_estimate"][5:], np.tile(wind.vector, (res.steps - 5, 1)),
                               atol=1e-3)
    _, m_lit, _ = fly(short_ref, LITERAL, wind=wind)
    assert m.path_error_rms_m < 0.5 * m_lit.path_error_rms_m
    # a known wind gives the same flight as the estimated one, up to the first steps
    _, m_known, _ = fly(short_ref, wind=wind, known=True)
    assert m_known.path_error_rms_m == pytest.approx(m.path_error_rms_m, rel=0.1, abs=0.2)


def test_default_expansion_and_rate_penalty_leave_no_bias(short_ref):
    """Two default choices each remove a bias of the plan against a varying reference
    input (the plant's command follows it every Te): ``reference_input = "linear"``
    (the 0.5 s hold's discretisation error is not corrected for) and ``rate_penalty =
    "deviation"`` (following the reference's own input moves costs nothing). Measured
    without wind, rate weights (1e6, 1e5): 0.0035 m rms, 0.072 m with the hold, 0.021 m
    with absolute moves."""
    base = dataclasses.replace(ControllerSettings(), rate_weight=(1e6, 1e5), horizon=7,
                               prediction_dt=0.5)
    _, m, _ = fly(short_ref, base)
    _, m_hold, _ = fly(short_ref, dataclasses.replace(base, reference_input="hold"))
    _, m_abs, _ = fly(short_ref, dataclasses.replace(base, rate_penalty="absolute"))
    assert m.path_error_rms_m < 0.01
    assert m.path_error_rms_m < m_hold.path_error_rms_m / 5.0
    assert m.path_error_rms_m < m_abs.path_error_rms_m / 3.0
    for mm in (m, m_hold, m_abs):
        assert mm.completed and mm.rate_violation_max == 0.0 and mm.input_violation_max == 0.0


def test_time_varying_model_and_rk4(short_ref):
    s = dataclasses.replace(ControllerSettings(), model="time-varying", discretization="rk4")
    _, m, _ = fly(short_ref, s)
    assert m.completed and m.path_error_max_m < 0.5 and m.rate_violation_max == 0.0


def test_start_off_the_reference_and_the_record(short_ref):
    res, m, _ = fly(short_ref, start=np.array([0.0, 15.0, 120.0]))
    assert np.hypot(*(res.y[0, :2] - [0.0, 15.0])) == 0.0
    assert m.completed

    dp = path_distance(short_ref, res.y[:, :2])
    assert dp[-500:].max() < 5.0 and dp[0] > 10.0            # converges onto the path
    # the tracking clock re-times past 10 m (tracking_retime), so it records its distance
    assert set(res.extras) == {"wind_estimate", "x_ref_used", "u_ref_used", "path_distance_m",
                               "turn_gain"}
    assert res.extras["x_ref_used"].shape == (res.steps, 3)
    assert res.extras["path_distance_m"][0] > 10.0 and res.extras["path_distance_m"][-1] < 5.0


class StallingPlant(UAV3DOFPlant):
    """Leaves its envelope after ``n`` steps."""

    def __init__(self, n: int) -> None:
        super().__init__()
        self.n = n
        self.k = 0

    def step(self, u_cmd, dt):
        super().step(u_cmd, dt)
        self.k += 1
        if self.k >= self.n:
            self.status = "stall: airspeed 9.0 m/s"


def test_a_plant_leaving_its_envelope_stops_the_run_and_keeps_the_data(short_ref):
    ctrl = TrackingMPC(short_ref, LIMITS, on_3dof())
    res = simulate(short_ref, ctrl, StallingPlant(250), 0.01)
    assert res.end == "stall: airspeed 9.0 m/s" and not res.ok
    assert res.steps == 250
    assert np.all(np.isfinite(res.y)) and res.t[-1] == pytest.approx(2.49)
    assert not compute_metrics(res, short_ref, LIMITS).completed
    back = SimResult.from_dict(res.to_dict())
    np.testing.assert_array_equal(back.u, res.u)


def test_runs_are_deterministic_and_stop_at_t_end(short_ref):
    a, _, _ = fly(short_ref, t_end=5.0)
    b, _, _ = fly(short_ref, t_end=5.0)
    np.testing.assert_array_equal(a.u, b.u)
    assert a.end == "time limit" and a.t[-1] == pytest.approx(5.0)


def test_bad_simulation_arguments(short_ref):
    ctrl = TrackingMPC(short_ref, LIMITS, on_3dof())
    with pytest.raises(ScenarioError, match="Te"):
        simulate(short_ref, ctrl, plant(), 0.0)
    with pytest.raises(ScenarioError, match="t_end"):
        simulate(short_ref, ctrl, plant(), 0.01, t_end=-1.0)
    with pytest.raises(ScenarioError, match="start"):
        simulate(short_ref, ctrl, plant(), 0.01, start=[1.0, np.nan, 0.0])


# --------------------------------------------------------------------------- the paper
@pytest.mark.slow
def test_paper_trajectory_without_wind_is_followed_to_its_end(paper_scenario, paper_trajectory):
    from flatmpc.sim.runner import run_case

    res, m = run_case(paper_scenario, paper_trajectory)
    assert m.completed
    assert m.path_error_max_m < 0.1 and m.tracking_error_rms_m < 0.05
    assert m.max_waypoint_miss_m < 0.05
    assert m.input_violation_max == 0.0 and m.rate_violation_max == 0.0
    assert m.solver_failures == 0


@pytest.mark.slow
def test_paper_trajectory_under_5_m_s_from_the_east(paper_scenario, paper_trajectory):
    from flatmpc.sim.runner import run_case

    sc = paper_scenario.with_(simulation=dataclasses.replace(
        paper_scenario.simulation, wind=Wind.from_meteo(5.0, np.pi / 2)))
    res, m = run_case(sc, paper_trajectory)
    assert m.completed
    assert m.path_error_rms_m < 0.05 and m.max_waypoint_miss_m < 0.1
    assert m.input_violation_max == 0.0 and m.rate_violation_max == 0.0
    assert res.tau[-1] >= paper_trajectory.tf - 1e-9


# --------------------------------------------------------------------------- command line
SHORT_TOML = """
name = "short"
[mission]
start = [0.0, 0.0, 100.0]
waypoints = [[400.0, 60.0], [800.0, 0.0]]
"""


@pytest.fixture(scope="module")
def short_scenario(tmp_path_factory):
    p = tmp_path_factory.mktemp("sc") / "short.toml"
    p.write_text(SHORT_TOML)
    return p


def test_default_start_is_on_the_flown_reference_under_a_strong_headwind(short_scenario):
    """Under 8 m/s from the north the short reference (flown north at ~25 m/s) is re-timed
    (σ < 1): the default start takes the airspeed and crab of that re-timed reference,
    so the flight starts without a transient."""
    from flatmpc.planning.planner import plan
    from flatmpc.sim.runner import run_case
    from flatmpc.formats.scenario_file import load_scenario

    sc = load_scenario(short_scenario)
    sc = sc.with_(simulation=dataclasses.replace(sc.simulation, wind=Wind.from_meteo(8.0, 0.0)))
    traj = plan(sc.mission, sc.limits, sc.planner).trajectory
    res, m = run_case(sc, traj, "tracking")
    assert res.tau[100] - res.tau[0] < 0.95 * (res.t[100] - res.t[0])     # re-timed
    x_used, u_used = res.extras["x_ref_used"], res.extras["u_ref_used"]
    # (step 0 has no wind estimate yet; the first differenced measurement gives it)
    assert res.y[10, 2] == pytest.approx(x_used[10, 2], abs=1e-3)
    assert res.y[10, 4] == pytest.approx(u_used[10, 0], abs=0.02)
    assert path_distance(traj, res.y[:300, :2]).max() < 0.05
    assert m.completed and m.path_error_max_m < 0.1


def test_simulate_command_writes_result_csv_metrics_and_figures(short_scenario, tmp_path, capsys):
    import csv
    import json

    from flatmpc.cli import main
    from flatmpc.formats.results import load_result

    out = tmp_path / "run"
    assert main(["simulate", str(short_scenario), "--wind", "3@90", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["completed"] and summary["wind"] == "3.0 m/s from 090°"
    assert summary["rate_violation_max"] == 0.0 and summary["input_violation_max"] == 0.0
    assert summary["linearization"]["error_bound_max"] > 0
    for f in ("result.npz", "trajectory.npz", "flight.csv", "metrics.json", "flight_3d.png",
              "errors_inputs.png"):
        assert (out / f).is_file()
    res = load_result(out / "result.npz")
    with open(out / "flight.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == res.steps == summary["steps"]
    # the metrics can be checked from the CSV alone: the commanded rates
    phi = np.array([float(r["phi"]) for r in rows])
    assert np.max(np.abs(np.diff(phi))) <= 0.04 * 0.01 + 1e-12
    assert json.loads((out / "metrics.json").read_text())["steps"] == res.steps


def test_simulate_command_errors_are_one_line(short_scenario, capsys, monkeypatch):
    from flatmpc.control import modes
    from flatmpc.cli import main

    assert main(["simulate", str(short_scenario), "--wind", "5@"]) == 2
    assert "--wind" in capsys.readouterr().err
    assert main(["simulate", str(short_scenario), "--wind", "30@90"]) == 2
    assert "minimum airspeed" in capsys.readouterr().err
    assert main(["simulate", str(short_scenario), "--start", "1,2,x"]) == 2
    assert "--start" in capsys.readouterr().err
    monkeypatch.setattr(modes, "MODES", {"tracking": modes.MODES["tracking"]})
    assert main(["simulate", str(short_scenario), "--mode", "path"]) == 2
    err = capsys.readouterr().err
    assert "not available yet" in err and err.count("\n") == 1


def test_simulate_starts_crabbed_into_the_plants_wind_and_allows_a_slowed_flight(paper_trajectory):
    """A plant that knows its wind starts crabbed into it (the wind-aware flat maps at t0);
    the default margin grows with the reference (a headwind slows the flight)."""
    from flatmpc.control.mpc.discretize import air_relative_reference
    from flatmpc.sim.loop import MARGIN_FRACTION, MIN_MARGIN_S

    tr = paper_trajectory
    wind = Wind.from_meteo(8.0, math.radians(225.0))
    ctrl = TrackingMPC(tr, LIMITS, on_3dof())
    res = simulate(tr, ctrl, UAV3DOFPlant(wind), 0.01, t_end=tr.t0 + 0.01)
    t0 = np.array([tr.t0])
    xw, uw = air_relative_reference(tr.system, tr.flags(t0, tr.system.q), wind.vector,
                                    tr.state(t0))
    x0, u0 = tr.state_input(tr.t0)
    assert res.y[0, 2] == pytest.approx(xw[0, 2], abs=1e-12)
    assert res.y[0, 4] == pytest.approx(uw[0, 0], abs=1e-12)
    assert abs(res.y[0, 2] - x0[0, 2]) > 0.1          # the crab is not the track's heading
    calm = simulate(tr, ctrl, UAV3DOFPlant(), 0.01, t_end=tr.t0 + 0.01)
    assert calm.y[0, 2] == pytest.approx(x0[0, 2], abs=1e-12)
    long = simulate(tr, ctrl, UAV3DOFPlant(wind), 0.5, margin_s=None).meta["t_end"]
    assert long == pytest.approx(tr.tf + max(MIN_MARGIN_S, MARGIN_FRACTION * (tr.tf - tr.t0)))
