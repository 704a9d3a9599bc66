"""Closest-point re-timing (8.20): exact nearest points on analytic curves, monotonicity,
no jump on a self-crossing path, the global first search and the re-timing policy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.interpolate import make_interp_spline

from flatmpc.errors import ScenarioError
from flatmpc.control.closest_point import ClosestPoint, Retimer, RetimingPolicy
from flatmpc.planning.trajectory import Trajectory

TOL_TAU = 1e-6      # s, on the closest-point time
TOL_DIST = 1e-6     # m, on the distance to the path
TOL_SPLINE = 1e-9   # relative, fast evaluation vs trajectory.flat

R, V = 300.0, 20.0  # circle radius [m] and speed [m/s]
W = V / R


def _traj(t: np.ndarray, pts: np.ndarray) -> Trajectory:
    return Trajectory(make_interp_spline(t, pts, k=5))


@pytest.fixture(scope="module")
def line() -> Trajectory:
    t = np.linspace(0.0, 60.0, 13)
    return _traj(t, np.c_[10.0 + 15.0 * t, -5.0 + 20.0 * t])   # 25 m/s, exactly linear


@pytest.fixture(scope="module")
def circle() -> Trajectory:
    # dense samples: the quintic interpolant is a circle to ~1e-10 m
    t = np.arange(0.0, 2 * math.pi / W + 1e-9, 0.1)
    return _traj(t, np.c_[R * np.cos(W * t), R * np.sin(W * t)])


@pytest.fixture(scope="module")
def eight() -> Trajectory:
    # lemniscate of Gerono, 800 m x 400 m, crossing itself at the origin at t = 0, T/2, T
    period = 150.0
    t = np.arange(0.0, period + 1e-9, 0.25)
    th = 2 * math.pi * t / period
    return _traj(t, np.c_[400.0 * np.sin(th), 400.0 * np.sin(th) * np.cos(th)])


def _circle_exact(p: np.ndarray) -> tuple[float, float]:
    ang = math.atan2(p[1], p[0]) % (2 * math.pi)
    return ang / W, abs(math.hypot(p[0], p[1]) - R)


# --------------------------------------------------------------- analytic references
def test_line_projection_exact(line):
    cp = ClosestPoint(line, window_s=60.0)
    rng = np.random.default_rng(1)
    v = np.array([15.0, 20.0])
    for _ in range(200):
        tt = rng.uniform(0.0, 60.0)
        off = rng.uniform(-80.0, 80.0) * np.array([-0.8, 0.6])
        p = np.array([10.0, -5.0]) + v * tt + off
        tau = cp.update(p, 0.0)
        assert abs(tau - tt) < TOL_TAU
        assert abs(cp.distance - np.linalg.norm(off)) < TOL_DIST


def test_line_window_bounds(line):
    """The minimum at either end of the window is returned exactly."""
    cp = ClosestPoint(line, window_s=5.0)
    p = np.array([10.0, -5.0]) + np.array([15.0, 20.0]) * 30.0
    assert cp.update(p, 40.0) == 40.0          # behind the window: stays at τ_prev
    assert abs(cp.update(p, 10.0) - 15.0) < TOL_TAU   # ahead: the window's end
    assert cp.update(p, 28.0) == pytest.approx(30.0, abs=TOL_TAU)


def test_circle_nearest_point(circle):
    cp = ClosestPoint(circle)
    rng = np.random.default_rng(2)
    for _ in range(300):
        tt = rng.uniform(3.0, 90.0)
        r = R + rng.uniform(-150.0, 150.0)
        p = r * np.array([math.cos(W * tt), math.sin(W * tt)])
        tau = cp.update(p, tt - rng.uniform(0.0, 3.0))
        t_ex, d_ex = _circle_exact(p)
        assert abs(tau - t_ex) < TOL_TAU
        assert abs(cp.distance - d_ex) < TOL_DIST


def test_matches_brute_force_within_window(eight):
    """Property: the result is the minimum of a dense scan of the window."""
    cp = ClosestPoint(eight, window_s=8.0, table_dt=0.1)
    rng = np.random.default_rng(3)
    for _ in range(100):
        lo = rng.uniform(0.0, 140.0)
        p = eight.flat(lo + rng.uniform(-3, 10))[0] + rng.normal(0.0, 30.0, 2)
        tau = cp.update(p, lo)
        tt = np.linspace(lo, min(lo + 8.0, eight.tf), 40001)
        d = np.linalg.norm(eight.flat(tt) - p, axis=1)
        assert lo <= tau <= lo + 8.0
        assert cp.distance <= d.min() + 1e-9
        assert cp.distance == pytest.approx(np.linalg.norm(eight.flat(tau)[0] - p), abs=1e-9)


def test_fast_evaluation_matches_spline(eight):
    cp = ClosestPoint(eight)
    rng = np.random.default_rng(4)
    for t in np.r_[eight.t0, eight.tf, rng.uniform(eight.t0, eight.tf, 50)]:
        J = cp.jet(float(t))
        for nu in range(3):
            ref = eight.flat(t, nu)[0]
            assert np.allclose(J[nu], ref, rtol=TOL_SPLINE, atol=TOL_SPLINE * 400.0)


# --------------------------------------------------------------- properties along a flight
def test_monotone_on_random_walk(circle):
    cp = ClosestPoint(circle)
    rng = np.random.default_rng(5)
    p = np.array([R, 0.0])
    tau = cp.reset(p)
    taus = [tau]
    for _ in range(3000):   # wanders forward and backward around the circle
        p = p + rng.normal(0.0, 3.0, 2)
        tau = cp.update(p, tau)
        taus.append(tau)
    assert np.all(np.diff(taus) >= 0.0)
    assert circle.t0 <= taus[0] and taus[-1] <= circle.tf


def test_figure_eight_does_not_jump(eight):
    """Flying the eight with an offset, τ_c stays on the current pass at the crossing."""
    cp = ClosestPoint(eight, window_s=5.0)
    Te = 0.05
    t = np.arange(0.0, eight.tf, Te)
    z, zd = eight.flat(t), eight.flat(t, 1)
    normal = np.c_[-zd[:, 1], zd[:, 0]] / np.linalg.norm(zd, axis=1)[:, None]
    pos = z + 15.0 * np.sin(0.1 * t)[:, None] * normal     # weaving ±15 m across the path
    tau = cp.reset(pos[0])
    taus = []
    for p in pos:
        tau = cp.update(p, tau)
        taus.append(tau)
    taus = np.array(taus)
    assert np.all(np.diff(taus) >= 0.0)
    assert np.max(np.abs(taus - t)) < 1.0       # never on another pass (T/2 = 75 s away)
    # the check has teeth: near the crossing, a global search does pick the other pass
    k = int(np.argmin(np.abs(t - 75.0)))
    p_cross = z[k] + 3.0 * (z[0] - z[k] + eight.flat(1.0)[0] - z[k])
    glob = ClosestPoint(eight, window_s=5.0).reset(p_cross)
    assert abs(glob - t[k]) > 30.0
    assert abs(cp.update(p_cross, t[k] - 0.5) - t[k]) < 2.0


def test_global_first_search(circle):
    """reset(): global over the reference (far start), or over an initial window."""
    p = np.array([-30.0, -800.0])
    t_ex, d_ex = _circle_exact(p)
    cp = ClosestPoint(circle)
    assert cp.reset(p) == pytest.approx(t_ex, abs=TOL_TAU)
    assert cp.distance == pytest.approx(d_ex, abs=TOL_DIST)
    limited = ClosestPoint(circle, initial_window_s=20.0)
    tau = limited.reset(p, t_start=10.0)
    assert 10.0 <= tau <= 30.0
    tt = np.linspace(10.0, 30.0, 20001)
    assert limited.distance <= np.linalg.norm(circle.flat(tt) - p, axis=1).min() + 1e-9


def test_end_of_reference(line):
    cp = ClosestPoint(line)
    far_ahead = np.array([10.0, -5.0]) + np.array([15.0, 20.0]) * 100.0
    assert cp.update(far_ahead, 58.0) == line.tf
    assert cp.update(far_ahead, line.tf) == line.tf
    assert cp.update(far_ahead, 1e9) == line.tf    # clipped into the span


# --------------------------------------------------------------- re-timing policy
def test_retimer_every_step_is_closest_point(circle):
    cp = ClosestPoint(circle)
    rt = Retimer(cp, Te=0.01)
    p0 = np.array([R + 5.0, 1.0])
    assert rt.reset(p0) == pytest.approx(_circle_exact(p0)[0], abs=TOL_TAU)
    tau = rt.tau
    for k in range(1, 50):
        p = (R + 5.0) * np.array([math.cos(W * k * 0.02), math.sin(W * k * 0.02)])
        expected = cp.update(p, tau)
        tau = rt.step(p)
        assert tau == expected and rt.retimed and rt.tau_c == tau


def test_retimer_threshold(circle):
    """Within the threshold τ advances by α·Te (8.34); beyond it, (8.20) re-times."""
    Te = 0.01
    rt = Retimer(ClosestPoint(circle), Te, RetimingPolicy(threshold=2.0))
    rt.reset(np.array([R, 0.0]))
    tau0 = rt.tau
    p_on = circle.flat(tau0 + 0.8 * Te)[0] + np.array([0.5, 0.0])
    assert rt.step(p_on, alpha=0.8) == pytest.approx(tau0 + 0.8 * Te, abs=1e-12)
    assert not rt.retimed and math.isnan(rt.tau_c) and rt.distance < 2.0
    # the vehicle is 3 s of path ahead: far from z(τ + Te), so τ is re-timed forward
    p_ahead = circle.flat(3.0)[0]
    tau = rt.step(p_ahead)
    assert rt.retimed and tau == pytest.approx(3.0, abs=TOL_TAU) and rt.tau_c == tau
    # a lagging vehicle holds τ back (forward-only: τ never decreases)
    p_behind = circle.flat(1.0)[0]
    assert rt.step(p_behind) == tau


# --------------------------------------------------------------- input checks
@pytest.mark.parametrize("kwargs, field", [
    ({"window_s": 0.0}, "window_s"),
    ({"window_s": math.nan}, "window_s"),
    ({"table_dt": -1.0}, "table_dt"),
    ({"window_s": 1.0, "table_dt": 2.0}, "table_dt"),
    ({"initial_window_s": 0.0}, "initial_window_s"),
    ({"max_iter": 0}, "max_iter"),
])
def test_bad_settings_name_the_field(line, kwargs, field):
    with pytest.raises(ScenarioError, match=field):
        ClosestPoint(line, **kwargs)


def test_bad_inputs(line):
    cp = ClosestPoint(line)
    with pytest.raises(ScenarioError, match="tau_prev"):
        cp.update(np.zeros(2), math.nan)
    with pytest.raises(ScenarioError, match="trajectory"):
        ClosestPoint("not a trajectory")  # type: ignore[arg-type]
    with pytest.raises(ScenarioError, match="retime_threshold"):
        RetimingPolicy(threshold=-1.0)
    # a non-finite measurement does not re-time
    assert cp.update(np.array([math.nan, 0.0]), 12.0) == 12.0
    assert math.isnan(cp.distance)
