"""L1 guidance on the 3-DOF plant: path error on a circle under wind, capture from far
away, limits honoured every step, the controller interface and input checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.interpolate import make_interp_spline

from flatmpc.control.base import SolverStatus
from flatmpc.errors import ScenarioError
from flatmpc.control.l1 import L1Guidance, L1Settings
from flatmpc.settings.limits import Limits
from flatmpc.sim.plant import UAV3DOFPlant
from flatmpc.planning.trajectory import Trajectory
from flatmpc.settings.wind import Wind

TE = 0.01
R, V = 300.0, 21.5          # circle radius [m], reference speed [m/s]
CENTER = np.array([0.0, R])
LIMITS = Limits()           # the chapter's: v_a in [18, 25], |Φ| <= 0.43, 0.2 m/s², 0.04 rad/s
EAST_5 = Wind.from_meteo(5.0, math.pi / 2)
RATE_TOL = 1e-12            # relative slack on the per-step rate bounds


@pytest.fixture(scope="module")
def circle() -> Trajectory:
    """1.5 laps of a right-hand circle from the origin, heading north."""
    w = V / R
    t = np.arange(0.0, 3 * math.pi / w, 0.5)
    return Trajectory(make_interp_spline(t, np.c_[R * np.sin(w * t), R * (1 - np.cos(w * t))], k=5))


def crab_heading(wind: Wind, course: float, va: float) -> float:
    """Heading whose air velocity plus the wind points along ``course``."""
    n = np.array([-math.sin(course), math.cos(course)])
    return course + math.asin(-(wind.vector @ n) / va)


def fly(traj, wind, start, heading, t_end, settings=L1Settings()):
    """The closed loop: u = ctrl.step(t, plant.output()); plant.step(u, Te)."""
    plant = UAV3DOFPlant(wind=wind, airspeed=(LIMITS.airspeed_min, LIMITS.airspeed_max),
                         bank=LIMITS.bank)
    plant.reset(np.asarray(start, float), heading, 21.5)
    ctrl = L1Guidance(traj, LIMITS, TE, settings)
    u_prev = np.array([21.5, 0.0])
    ctrl.reset(0.0, plant.output(), u_prev)
    n = int(round(t_end / TE))
    ys, us, taus = [plant.output()], [u_prev], []
    for k in range(n):
        u = ctrl.step(k * TE, ys[-1])
        assert ctrl.info.status == SolverStatus.NO_SOLVER
        assert ctrl.info.tau == ctrl.info.tau_c
        taus.append(ctrl.info.tau)
        plant.step(u, TE)
        ys.append(plant.output())
        us.append(u)
    return np.array(ys), np.array(us), np.array(taus), ctrl


def circle_error(y: np.ndarray) -> np.ndarray:
    return np.abs(np.hypot(y[:, 0] - CENTER[0], y[:, 1] - CENTER[1]) - R)


def assert_limits(u: np.ndarray) -> None:
    du = np.abs(np.diff(u, axis=0))
    assert np.all(np.abs(u[:, 1]) <= LIMITS.bank)
    assert np.all((u[:, 0] >= LIMITS.airspeed_min) & (u[:, 0] <= LIMITS.airspeed_max))
    assert du[:, 1].max() <= LIMITS.bank_rate * TE * (1 + RATE_TOL)
    assert du[:, 0].max() <= LIMITS.airspeed_rate * TE * (1 + RATE_TOL)


def test_follows_circle_under_east_wind(circle):
    """5 m/s from the east, starting on the path wings level: after the roll-in the path
    error is centimetres, and the wind estimate converges to the true wind."""
    y, u, tau, ctrl = fly(circle, EAST_5, (0.0, 0.0, 150.0), crab_heading(EAST_5, 0.0, 21.5), 75.0)
    e = circle_error(y)
    settled = e[int(30.0 / TE):]
    assert np.sqrt(np.mean(settled ** 2)) < 0.1
    assert settled.max() < 0.5
    assert e.max() < 20.0                   # the roll-in from wings level at 0.04 rad/s
    assert_limits(u)
    assert np.all(np.diff(tau) >= 0.0)
    assert np.allclose(ctrl.wind_estimate, EAST_5.vector, atol=1e-3)
    assert np.all(u[1:, 0] == pytest.approx(21.5))   # constant airspeed (mid-range)


def test_capture_from_far_away(circle):
    """From 400 m off the path, the vehicle joins it without a rate-limit limit cycle."""
    y, u, tau, _ = fly(circle, EAST_5, (0.0, -400.0, 150.0), 0.0, 80.0)
    e = circle_error(y)
    assert tau[0] == pytest.approx(0.0, abs=0.5)       # joined at the closest point
    assert e[int(70.0 / TE):].max() < 0.5
    assert_limits(u)


def test_park_law_on_circle(circle):
    """The original form (reference point on the curved path, no feed-forward): a
    steady offset of a couple of metres with K = 4ζ² = 2.25 (PX4's default ζ = 0.75)."""
    st = L1Settings(law="park")
    y, u, _, _ = fly(circle, Wind(), (0.0, 0.0, 150.0), 0.0, 60.0, st)
    settled = circle_error(y)[int(40.0 / TE):]
    assert settled.max() < 4.0
    assert_limits(u)


def test_bad_measurement_holds_the_command(circle):
    ctrl = L1Guidance(circle, LIMITS, TE)
    y0 = np.array([0.0, 0.0, 0.0, 150.0, 21.5, 0.0])
    ctrl.reset(0.0, y0, np.array([21.5, 0.1]))
    bad = y0.copy()
    bad[0] = math.nan
    u = ctrl.step(0.01, bad)
    assert ctrl.info.status == SolverStatus.BAD_MEASUREMENT
    assert np.array_equal(u, [21.5, 0.1])
    u = ctrl.step(0.02, y0)
    assert ctrl.info.status == SolverStatus.NO_SOLVER
    assert abs(u[1] - 0.1) <= LIMITS.bank_rate * TE


def test_beyond_the_end_flies_the_final_tangent():
    """Past t_f the reference continues straight: no curvature feed-forward there."""
    w = V / R
    t = np.arange(0.0, 40.0, 0.5)           # a third of a lap: no other pass nearby
    arc = Trajectory(make_interp_spline(t, np.c_[R * np.sin(w * t), R * (1 - np.cos(w * t))], k=5))
    ctrl = L1Guidance(arc, LIMITS, TE)
    zf, vf = arc.flat(arc.tf)[0], arc.flat(arc.tf, 1)[0]
    psi = math.atan2(vf[1], vf[0])
    p = zf + 50.0 * vf / np.linalg.norm(vf)
    y = np.array([p[0], p[1], psi, 150.0, 21.5, 0.0])
    ctrl.reset(0.0, y, np.array([21.5, 0.0]))
    for k in range(100):
        u = ctrl.step(0.01 * (k + 1), y)
    assert ctrl.info.tau == arc.tf
    assert u[1] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("kwargs, field", [
    ({"period": 0.0}, "period"),
    ({"damping": 3.0}, "damping"),
    ({"airspeed": -1.0}, "airspeed"),
    ({"law": "pure"}, "law"),
    ({"capture_angle": 2.0}, "capture_angle"),
    ({"jerk_margin": 1.5}, "jerk_margin"),
    ({"wind": (0.0, 5.0)}, "wind"),
    ({"crab_correction": 1}, "crab_correction"),
])
def test_bad_settings_name_the_field(kwargs, field):
    with pytest.raises(ScenarioError, match=field):
        L1Settings(**kwargs)


def test_bad_arguments(circle):
    with pytest.raises(ScenarioError, match="Te"):
        L1Guidance(circle, LIMITS, 0.0)
    with pytest.raises(ScenarioError, match="limits"):
        L1Guidance(circle, None, TE)  # type: ignore[arg-type]
    ctrl = L1Guidance(circle, LIMITS, TE)
    with pytest.raises(ScenarioError, match="y0"):
        ctrl.reset(0.0, np.zeros(3), np.array([21.5, 0.0]))
    with pytest.raises(ScenarioError, match="u0"):
        ctrl.reset(0.0, np.zeros(6), np.array([math.nan, 0.0]))
