"""The 3-DOF UAV: flat maps against the dynamics, Jacobians and rates against finite differences."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import BSpline

from flatmpc.models.uav3dof import G, UAV3DOF
from flatmpc.planning.spline import clamped_knots

RTOL = 1e-6
SYS = UAV3DOF()


def random_spline(seed: int, n_seg: int = 4) -> BSpline:
    """A smooth degree-5 flight-like flat output: a random walk of control points."""
    rng = np.random.default_rng(seed)
    knots = clamped_knots(np.linspace(0.0, 40.0, n_seg + 1), 5)
    n_c = len(knots) - 6
    heading = np.cumsum(rng.uniform(-0.5, 0.5, n_c))
    steps = 40.0 * np.column_stack([np.cos(heading), np.sin(heading)])
    return BSpline(knots, np.cumsum(steps, axis=0), 5)


def flags_of(spl: BSpline, t: np.ndarray, order: int = 3) -> np.ndarray:
    return np.stack([spl.derivative(i)(t) if i else spl(t) for i in range(order + 1)])


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000))
def test_flat_maps_satisfy_the_dynamics(seed):
    """x = Φ0(z), u = Φ1(z) must satisfy ẋ = f(x, u) (8.35) exactly."""
    spl = random_spline(seed)
    t = np.linspace(0.5, 39.5, 400)
    fl = flags_of(spl, t)
    x, u = SYS.state(fl), SYS.input(fl)
    # ẋ of the state: position derivative is ż, heading derivative by the chain rule
    h = 1e-5
    xp = SYS.state(flags_of(spl, t + h))
    xm = SYS.state(flags_of(spl, t - h))
    xdot = (xp - xm) / (2 * h)
    f = SYS.dynamics(x, u)
    np.testing.assert_allclose(f[:, :2], fl[1], rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(f[:, 2], xdot[:, 2], rtol=1e-5, atol=1e-7)


def test_heading_is_continuous_for_every_direction():
    """atan2 + unwrap: a full circle flown westward gives a monotone heading (no arctan branch jumps)."""
    t = np.linspace(0, 2 * np.pi, 500)
    r = 200.0
    fl = np.stack([
        np.column_stack([r * np.cos(t), r * np.sin(t)]),
        np.column_stack([-r * np.sin(t), r * np.cos(t)]),
        np.column_stack([-r * np.cos(t), -r * np.sin(t)]),
    ])
    psi = SYS.state(fl)[:, 2]
    assert np.all(np.diff(psi) > 0)
    np.testing.assert_allclose(psi[-1] - psi[0], 2 * np.pi, atol=1e-2)
    # counter-clockwise in (north, east) coordinates = turning right = positive bank
    assert np.all(SYS.input(fl)[:, 1] > 0)
    np.testing.assert_allclose(np.tan(SYS.input(fl)[:, 1]), r / G, rtol=1e-12)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 10_000))
def test_input_rate_matches_finite_differences(seed):
    spl = random_spline(seed)
    t = np.linspace(1.0, 39.0, 200)
    h = 1e-5
    rate = SYS.input_rate(flags_of(spl, t))
    fd = (SYS.input(flags_of(spl, t + h)) - SYS.input(flags_of(spl, t - h))) / (2 * h)
    np.testing.assert_allclose(rate, fd, rtol=1e-5, atol=1e-8)
    # the generic chain-rule default of FlatSystem agrees too
    from flatmpc.models.flat import FlatSystem

    generic = FlatSystem.input_rate(SYS, flags_of(spl, t))
    np.testing.assert_allclose(generic, rate, rtol=1e-5, atol=1e-8)


@settings(max_examples=30, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(15.0, 30.0), st.floats(-0.6, 0.6))
def test_jacobians_match_finite_differences(psi, va, phi):
    x = np.array([10.0, -5.0, psi])
    u = np.array([va, phi])
    fx, fu = SYS.jacobians(x, u)
    fx_fd, fu_fd = super(UAV3DOF, SYS).jacobians(x, u)  # FlatSystem's central differences
    np.testing.assert_allclose(fx, fx_fd, rtol=RTOL, atol=1e-6)
    np.testing.assert_allclose(fu, fu_fd, rtol=RTOL, atol=1e-6)
    bx, bu = SYS.jacobians_batch(x[None], u[None])
    np.testing.assert_allclose(bx[0], fx, rtol=1e-14)
    np.testing.assert_allclose(bu[0], fu, rtol=1e-14)


def test_wind_enters_the_position_rates():
    f = SYS.dynamics(np.array([0.0, 0.0, 0.0]), np.array([20.0, 0.0]), np.array([0.0, -5.0]))
    np.testing.assert_allclose(f, [20.0, -5.0, 0.0])
