"""Fault injection: solver failures, sensor faults, envelope exits, bad files, bad CLI input.

Every flight here is a ~40 s reference (start and two waypoints) flown by the default
tracking MPC on the 3-DOF plant. Each closed-loop run is saved and loaded back; the
suite counts bad inputs tried, faults injected, crashes (must be 0) and results lost
(must be 0), printed at the end of the session with the fuzz counts.
"""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flatmpc.control.base import Controller, SolverStatus
from flatmpc.errors import ResultFileError, ScenarioError, SimulationError, TrajectoryFileError
from flatmpc.control.guard import MeasurementGuard
from flatmpc.sim.sensors import SensorFaults
from flatmpc.formats.results import load_result, load_trajectory, save_result, save_trajectory
from flatmpc.sim.metrics import compute_metrics
from flatmpc.control.modes import make_controller
from flatmpc.planning.planner import plan
from flatmpc.sim.plant import UAV3DOFPlant
from flatmpc.settings.scenario import Mission
from flatmpc.formats.scenario_file import load_scenario
from flatmpc.sim.loop import SimResult, simulate
from tests._model import on_3dof

from .conftest import FUZZ_COUNTS

BAD_INPUTS = "fault suite: bad inputs tried"
FAULTS = "fault suite: faults injected"
CRASHES = "fault suite: crashes"
LOST = "fault suite: results lost"
for _k in (BAD_INPUTS, FAULTS, CRASHES, LOST):
    FUZZ_COUNTS[_k] += 0

#: Path error of a clean flight [m]; a guarded flight with NaN/outliers stays within it.
CLEAN_PATH_TOL_M = 2.0
#: Path error with every 5th QP failing (the shifted plan is flown open loop then) [m].
FLAKY_PATH_TOL_M = 5.0
#: Bound on the path error with noise and delay on top [m]. Measured 1.08 m max (161 m
#: before the wind estimator averaged its first raw estimates instead of starting at one:
#: 5 cm of position noise differenced over Te = 0.01 s is a wind of several m/s).
NOISY_PATH_TOL_M = 3.0
PAPER_TOML = Path(__file__).resolve().parents[1] / "src" / "flatmpc" / "scenarios" / "paper.toml"


@pytest.fixture(scope="module")
def case():
    sc = load_scenario("paper").with_(mission=Mission(
        np.array([0.0, 0.0, 150.0]), np.array([[500.0, 0, 150], [600, 400, 150]])))
    return sc, plan(sc.mission, sc.limits, sc.planner).trajectory


def _plant(sc):
    lim = sc.limits
    return UAV3DOFPlant(airspeed=(lim.airspeed_min, lim.airspeed_max), bank=lim.bank)


def _fly(traj, ctrl, plant, sc, tmp_path: Path, name: str) -> SimResult:
    """simulate + save/load round trip, counting crashes and lost results."""
    try:
        res = simulate(traj, ctrl, plant, sc.controller.Te)
    except Exception:
        FUZZ_COUNTS[CRASHES] += 1
        raise
    path = tmp_path / f"{name}.npz"
    try:
        save_result(path, res)
        back = load_result(path)
        ok = back.steps == res.steps and back.end == res.end and np.array_equal(back.u, res.u)
    except Exception:   # noqa: BLE001 - any failure to recover the result counts as lost
        ok = False
    if not ok:
        FUZZ_COUNTS[LOST] += 1
    assert ok, f"{name}: result not recovered from {path}"
    return res


class Spy(Controller):
    """Passes through to ``inner`` and remembers whether every measurement was finite."""

    def __init__(self, inner: Controller) -> None:
        self.inner = inner
        self.seen_nonfinite = 0
        self.steps = 0

    @property
    def info(self):
        return self.inner.info

    @property
    def record(self):
        return self.inner.record

    def reset(self, t0, y0, u0):
        self.inner.reset(t0, y0, u0)

    def step(self, t, y):
        self.steps += 1
        self.seen_nonfinite += int(not np.all(np.isfinite(y)))
        return self.inner.step(t, y)


# ----------------------------------------------------------------- QP solver failures
@pytest.mark.parametrize("every", [5, 1])
def test_solver_failures_fall_back_and_are_counted(case, tmp_path, every):
    sc, traj = case
    ctrl = make_controller("tracking", sc, traj)
    real = ctrl.mpc._solver_solve
    calls = {"n": 0, "failed": 0}

    def flaky():
        calls["n"] += 1
        if calls["n"] % every == 0:
            calls["failed"] += 1
            return -2, None, 0, "injected failure"     # OSQP_MAX_ITER_REACHED-like
        return real()

    ctrl.mpc._solver_solve = flaky
    res = _fly(traj, ctrl, _plant(sc), sc, tmp_path, f"qp{every}")
    FUZZ_COUNTS[FAULTS] += calls["failed"]
    m = compute_metrics(res, traj, sc.limits)
    assert calls["failed"] > 0
    assert m.solver_failures == calls["failed"]
    assert np.isin(res.status, (SolverStatus.FALLBACK_SHIFT, SolverStatus.FALLBACK_REF)).sum() == calls["failed"]
    assert m.input_violation_max == 0.0 and m.rate_violation_max == 0.0
    assert np.all(np.isfinite(res.u))
    assert res.end == "end of reference"
    # every 5th: feedback most of the time; always: the reference input, open loop, on
    # the nominal plant without wind -- both fly the plan
    assert m.completed and m.path_error_max_m < FLAKY_PATH_TOL_M, m


@pytest.mark.parametrize("search", ["probes", "gradient"])
def test_speed_searches_survive_failed_solves(case, tmp_path, monkeypatch, search):
    """Every 7th QP of the ``speed`` mode fails (the applied one, a probe or the gradient
    search's curvature probe): the probes fly the best probe that solved (no fallback),
    the gradient search's failed steps fall back and are counted; α stays in its bounds
    and the flight completes."""
    from flatmpc.control.mpc import LinearMPC, PathSettings, SpeedMPC

    sc, traj = case
    ctrl = SpeedMPC(traj, sc.limits, on_3dof(sc.controller), path=PathSettings(alpha_search=search))
    real = LinearMPC._solver_solve
    calls = {"n": 0, "failed": 0}

    def flaky(self):
        calls["n"] += 1
        if calls["n"] % 7 == 0:
            calls["failed"] += 1
            return -2, None, 0, "injected failure"
        return real(self)

    monkeypatch.setattr(LinearMPC, "_solver_solve", flaky)
    res = _fly(traj, ctrl, _plant(sc), sc, tmp_path, f"speed-{search}")
    FUZZ_COUNTS[FAULTS] += calls["failed"]
    m = compute_metrics(res, traj, sc.limits)
    lo, hi = sc.controller.alpha_bounds
    assert calls["failed"] > 0 and m.solver_failures <= calls["failed"]
    assert (m.solver_failures > 0) == (search == "gradient")
    assert np.all((res.alpha >= lo) & (res.alpha <= hi)) and np.all(np.isfinite(res.u))
    assert m.input_violation_max == 0.0 and m.rate_violation_max == 0.0
    assert m.completed and m.path_error_max_m < FLAKY_PATH_TOL_M, m


# ----------------------------------------------------------------- sensor faults
def test_sensor_faults_wrapper():
    true = UAV3DOFPlant()
    p = SensorFaults(true, delay_steps=3)
    assert p.name == "3dof+faults"
    p.reset(np.array([0.0, 0.0, 100.0]), 0.0, 20.0)
    outs = [true.output()]
    for _ in range(6):
        p.step(np.array([20.0, 0.1]), 0.1)
        outs.append(true.output())
    np.testing.assert_array_equal(p.output(), outs[-4])      # 3 steps late
    assert p.t == pytest.approx(0.6) and p.status == "ok"
    a = SensorFaults(UAV3DOFPlant(), noise_std=[1.0] * 6, nan_rate=0.5, seed=4)
    b = SensorFaults(UAV3DOFPlant(), noise_std=[1.0] * 6, nan_rate=0.5, seed=4)
    for q in (a, b):
        q.reset(np.zeros(3), 0.0, 20.0)
        q.step(np.array([20.0, 0.0]), 0.1)
    np.testing.assert_array_equal(a.output(), b.output())
    for kw, field in [({"noise_std": [1.0, 2.0]}, "noise_std"), ({"delay_steps": -1}, "delay_steps"),
                      ({"nan_rate": 1.5}, "nan_rate"), ({"outlier_rate": float("nan")}, "outlier_rate")]:
        FUZZ_COUNTS[BAD_INPUTS] += 1
        with pytest.raises(ScenarioError, match=field):
            SensorFaults(UAV3DOFPlant(), **kw)


def test_sensor_faults_pass_the_vertical_reference_to_the_vehicle():
    # the altitude reference is the vehicle's, not the sensors': a noisy 3-D mission climbs
    true = UAV3DOFPlant()
    p = SensorFaults(true, noise_std=[0.05] * 6, delay_steps=2, seed=1)
    p.reset(np.array([0.0, 0.0, 100.0]), 0.0, 20.0)
    for k in range(100):
        p.command_altitude(100.0 + 2.0 * 0.1 * k, 2.0)
        p.step(np.array([20.0, 0.0]), 0.1)
    assert true.output()[3] == pytest.approx(120.0, abs=1.0)


def test_guard_forwards_only_what_the_inner_has(case):
    sc, traj = case
    g = MeasurementGuard(make_controller("tracking", sc, traj), sc.limits)
    assert not hasattr(g, "references") and not hasattr(g, "switches")
    assert not hasattr(g, "no_such_attribute")

    class Replanning(Spy):
        references = ("r0",)
        reference_index = 0

    g2 = MeasurementGuard(Replanning(make_controller("tracking", sc, traj)), sc.limits)
    assert g2.references == ("r0",) and g2.reference_index == 0
    FUZZ_COUNTS[BAD_INPUTS] += 2
    with pytest.raises(ScenarioError, match="max_jump_m"):
        MeasurementGuard(g2.controller, sc.limits, max_jump_m=-1.0)
    with pytest.raises(SimulationError, match="initial measurement"):
        g2.reset(0.0, np.array([0, 0, 0, 150, np.nan, 0]), np.array([20.0, 0]))


@pytest.mark.parametrize("noisy", [False, True], ids=["nan+outliers", "nan+outliers+noise+delay"])
def test_guard_keeps_nan_and_outliers_from_the_controller(case, tmp_path, noisy):
    sc, traj = case
    spy = Spy(make_controller("tracking", sc, traj))
    guard = MeasurementGuard(spy, sc.limits)
    kw = {"noise_std": (0.05, 0.05, 1e-3, 0.05, 0.02, 5e-4), "delay_steps": 3} if noisy else {}
    plant = SensorFaults(_plant(sc), nan_rate=0.05, outlier_rate=0.01, seed=3, **kw)
    res = _fly(traj, guard, plant, sc, tmp_path, f"sensor{int(noisy)}")
    FUZZ_COUNTS[FAULTS] += sum(plant.injected.values())
    assert plant.injected["nan"] > 0 and plant.injected["outlier"] > 0
    assert spy.seen_nonfinite == 0 and spy.steps == res.steps
    assert 0 < guard.rejected <= sum(plant.injected.values())
    assert (res.status == SolverStatus.BAD_MEASUREMENT).sum() == guard.rejected
    assert res.extras["measurement_rejected"].sum() == guard.rejected
    assert np.all(np.isfinite(res.extras["y_used"])) and np.all(np.isfinite(res.u))
    assert res.end == "end of reference"
    # path error of the measurements the controller used, and of the true final position
    m = compute_metrics(dataclasses.replace(res, y=res.extras["y_used"]), traj, sc.limits)
    assert m.input_violation_max == 0.0 and m.rate_violation_max == 0.0
    tol = NOISY_PATH_TOL_M if noisy else CLEAN_PATH_TOL_M
    assert m.path_error_max_m < tol, m
    assert m.completed
    end = np.asarray(traj.waypoints, float)[-1, :2]
    assert np.hypot(*(plant.plant.x[:2] - end)) < 10.0


# ----------------------------------------------------------------- envelope exit
class StallingPlant(UAV3DOFPlant):
    """A 3-DOF plant that reports a stall after ``t_stall`` seconds."""

    t_stall = 10.0

    def step(self, u_cmd, dt):
        super().step(u_cmd, dt)
        if self.t >= self.t_stall - 1e-9:
            self.status = f"stall: airspeed {self.u[0] - 10:.1f} m/s"


def test_envelope_exit_stops_the_run_and_keeps_the_data(case, tmp_path):
    sc, traj = case
    plant = StallingPlant(airspeed=(18.0, 25.0), bank=0.43)
    ctrl = make_controller("tracking", sc, traj, plant=plant)
    res = _fly(traj, ctrl, plant, sc, tmp_path, "stall")
    FUZZ_COUNTS[FAULTS] += 1
    assert res.end.startswith("stall: airspeed") and not res.ok
    assert res.t[-1] == pytest.approx(StallingPlant.t_stall - sc.controller.Te, abs=1e-9)
    back = load_result(tmp_path / "stall.npz")
    assert back.end == res.end
    for k in ("t", "y", "u", "status", "x_ref"):
        np.testing.assert_array_equal(getattr(back, k), getattr(res, k))
    m = compute_metrics(back, traj, sc.limits)
    assert not m.completed and m.end == res.end


# ----------------------------------------------------------------- bad files
def test_truncated_and_foreign_files(case, tmp_path):
    sc, traj = case
    res = simulate(traj, make_controller("tracking", sc, traj), _plant(sc), sc.controller.Te, t_end=1.0)
    rp, tp = tmp_path / "result.npz", tmp_path / "traj.npz"
    save_result(rp, res)
    save_trajectory(tp, traj)
    cut_r, cut_t = tmp_path / "cut_result.npz", tmp_path / "cut_traj.npz"
    cut_r.write_bytes(rp.read_bytes()[: rp.stat().st_size // 2])
    cut_t.write_bytes(tp.read_bytes()[: tp.stat().st_size // 2])
    text = tmp_path / "notes.npz"
    text.write_text("not an archive\n")
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, a=np.arange(3))
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    cases = [(load_result, cut_r, ResultFileError), (load_result, text, ResultFileError),
             (load_result, foreign, ResultFileError), (load_result, tp, ResultFileError),
             (load_result, empty, ResultFileError), (load_result, tmp_path / "missing.npz", ResultFileError),
             (load_trajectory, cut_t, TrajectoryFileError), (load_trajectory, text, TrajectoryFileError),
             (load_trajectory, foreign, TrajectoryFileError), (load_trajectory, rp, TrajectoryFileError),
             (load_trajectory, empty, TrajectoryFileError)]
    for load, path, err in cases:
        FUZZ_COUNTS[BAD_INPUTS] += 1
        with pytest.raises(err) as e:
            load(path)
        msg = str(e.value)
        assert path.name in msg and len(msg.splitlines()) == 1, msg
    # the good files still load
    assert load_result(rp).steps == res.steps
    assert load_trajectory(tp).tf == traj.tf


# ----------------------------------------------------------------- bad CLI input
def _toml(tmp_path: Path, name: str, old: str, new: str) -> str:
    text = PAPER_TOML.read_text()
    if old.startswith("waypoints"):
        text, n = re.subn(r"waypoints = \[.*?\n\]", new, text, count=1, flags=re.DOTALL)
        if n != 1:
            raise RuntimeError(f"no multi-line waypoints list in {PAPER_TOML}")
    else:
        if old not in text:
            raise RuntimeError(f"{old!r} not in {PAPER_TOML}")
        text = text.replace(old, new, 1)
    p = tmp_path / f"{name}.toml"
    p.write_text(text)
    return str(p)


def _cli_cases(tmp_path: Path) -> list[tuple[list[str], str]]:
    """(arguments, text the one stderr line must contain)."""
    return [
        (["simulate", "--wind", "30@90"], "--wind"),
        (["simulate", "--wind", "abc"], "--wind"),
        (["simulate", "--start", "1e7,0,150"], "--start"),
        (["simulate", "--start", "nan,0,0"], "--start"),
        (["trajectory", _toml(tmp_path, "te0", "Te = 0.01", "Te = 0")], "Te"),
        (["trajectory", _toml(tmp_path, "h0", "Te = 0.01\n", "Te = 0.01\nhorizon = 0\n")], "horizon"),
        (["trajectory", _toml(tmp_path, "minmax", "airspeed = [18.0, 25.0]", "airspeed = [25.0, 18.0]")],
         "airspeed"),
        (["trajectory", _toml(tmp_path, "negrate", "bank_rate = 0.04", "bank_rate = -0.04")], "bank_rate"),
        (["trajectory", _toml(tmp_path, "single", "waypoints", "waypoints = [[0.0, 0.0, 150.0]]")],
         "waypoints"),
        (["trajectory", _toml(tmp_path, "close", "waypoints",
                              "waypoints = [[60.0, 0.0, 150.0], [60.0, 40.0, 150.0], [0.0, 40.0, 150.0]]"
                              "\n[planner]\ndetours = false")],
         "waypoint"),
    ]


def _run_all(cases: list[tuple[list[str], str]]) -> list[subprocess.CompletedProcess]:
    """Run the CLI cases two at a time (2 cores)."""
    out: list[subprocess.CompletedProcess] = []
    for i in range(0, len(cases), 2):
        procs = [(args, subprocess.Popen([sys.executable, "-m", "flatmpc.cli", *args],
                                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
                 for args, _ in cases[i:i + 2]]
        for args, p in procs:
            so, se = p.communicate(timeout=120)
            out.append(subprocess.CompletedProcess(args, p.returncode, so, se))
    return out


def _check_one_line(r: subprocess.CompletedProcess, field: str) -> None:
    FUZZ_COUNTS[BAD_INPUTS] += 1
    if "Traceback" in r.stderr or r.returncode not in (0, 2):
        FUZZ_COUNTS[CRASHES] += 1
    assert r.returncode != 0, (r.args, r.stdout[-300:])
    assert "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert field in lines[0], (field, lines[0])


def test_bad_cli_input_is_one_line_naming_the_field(tmp_path):
    cases = _cli_cases(tmp_path)
    for r, (_, field) in zip(_run_all(cases), cases):
        _check_one_line(r, field)


def test_unknown_mode_is_one_line():
    r = subprocess.run([sys.executable, "-m", "flatmpc.cli", "simulate", "--mode", "nope"],
                       capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode != 0 and "Traceback" not in r.stderr
    FUZZ_COUNTS[BAD_INPUTS] += 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--mode" in lines[0], r.stderr


def test_cli_sensor_faults_keep_the_flight_and_the_metrics(tmp_path):
    """Sensor faults configured from the command line: NaNs and outliers are rejected by the
    guard the runner always installs; the metrics are computed on the positions used."""
    r = subprocess.run([sys.executable, "-m", "flatmpc.cli", "simulate", "paper", "--nan-rate", "0.05",
                        "--outlier-rate", "0.01", "--json", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=300, check=False)
    assert r.returncode == 0, r.stderr
    import json

    m = json.loads(r.stdout)
    FUZZ_COUNTS[FAULTS] += 1
    assert m["completed"] and m["path_error_rms_m"] < 2.0 and m["rate_violation_max"] == 0.0
    assert (tmp_path / "flight.csv").exists() and (tmp_path / "result.npz").exists()
