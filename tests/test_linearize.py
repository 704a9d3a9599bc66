"""Discretization, Jacobians, the linearization table and Voronoi selection (Sect. 8.3.1)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.interpolate import make_interp_spline
from scipy.linalg import solve_discrete_are

from flatmpc.errors import ScenarioError
from flatmpc.models.flat import FlatSystem
from flatmpc.control.mpc.linearization import LinearizationTable
from flatmpc.control.mpc.discretize import (air_relative_reference, dare_batch, discrete_jacobians, discretize, wind_jacobian)
from flatmpc.models.uav3dof import UAV3DOF
from flatmpc.planning.trajectory import Trajectory

FD_TOL = 1e-6        # relative, central differences of smooth maps
EXACT = 1e-10        # identities that hold up to rounding


def sine_reference(duration: float = 60.0, v: float = 20.0, amp: float = 100.0,
                   om: float = 0.1, system: FlatSystem | None = None) -> Trajectory:
    """Degree-5 spline through ``(v t, amp sin(om t))``: gentle turns both ways."""
    t = np.linspace(0.0, duration, int(duration) + 1)
    z = np.column_stack([v * t, amp * np.sin(om * t)])
    bc0 = [(1, [v, amp * om]), (2, [0.0, 0.0])]
    bc1 = [(1, [v, amp * om * np.cos(om * duration)]), (2, [0.0, -amp * om**2 * np.sin(om * duration)])]
    return Trajectory(make_interp_spline(t, z, k=5, bc_type=(bc0, bc1)), system, altitude=100.0)


class FDOnlyUAV(UAV3DOF):
    """The UAV seen as a user's model: no batch Jacobians, finite-difference ``jacobians``."""

    jacobians_batch = None  # type: ignore[assignment]
    jacobians = FlatSystem.jacobians  # type: ignore[assignment]


def _points(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    x = np.column_stack([rng.uniform(-500, 500, n), rng.uniform(-500, 500, n), rng.uniform(-7, 7, n)])
    u = np.column_stack([rng.uniform(18, 25, n), rng.uniform(-0.43, 0.43, n)])
    return x, u


def _fd_jacobians(system, x, u, dt, method, d=None, h=1e-6):
    nx, nu = x.size, u.size
    A = np.empty((nx, nx))
    B = np.empty((nx, nu))
    for i in range(nx):
        e = np.zeros(nx)
        e[i] = h
        A[:, i] = (discretize(system, x + e, u, dt, method, d) - discretize(system, x - e, u, dt, method, d)) / (2 * h)
    for i in range(nu):
        e = np.zeros(nu)
        e[i] = h
        B[:, i] = (discretize(system, x, u + e, dt, method, d) - discretize(system, x, u - e, dt, method, d)) / (2 * h)
    return A, B


@pytest.mark.parametrize("method", ["euler", "rk4"])
@pytest.mark.parametrize("system", [UAV3DOF(), FDOnlyUAV()], ids=["analytic", "finite-diff"])
def test_discrete_jacobians_match_finite_differences(method, system):
    rng = np.random.default_rng(1)
    x, u = _points(rng, 20)
    d = np.array([1.5, -4.0])
    fd, A, B = discrete_jacobians(system, x, u, 0.5, method, d)
    np.testing.assert_allclose(fd, discretize(system, x, u, 0.5, method, d), rtol=EXACT, atol=EXACT)
    for i in range(len(x)):
        An, Bn = _fd_jacobians(system, x[i], u[i], 0.5, method, d)
        np.testing.assert_allclose(A[i], An, rtol=FD_TOL, atol=FD_TOL * 30)
        np.testing.assert_allclose(B[i], Bn, rtol=FD_TOL, atol=FD_TOL * 30)


def test_euler_is_eq_8_7_and_rk4_is_more_accurate():
    sys_ = UAV3DOF()
    x = np.array([0.0, 0.0, 0.3])
    u = np.array([22.0, 0.3])
    np.testing.assert_allclose(discretize(sys_, x, u, 0.1), x + 0.1 * sys_.dynamics(x, u), atol=EXACT)
    # exact solution of a coordinated turn at constant bank: a circular arc
    r = sys_.dynamics(x, u)[2]
    T = 2.0
    exact = np.array([22.0 / r * (np.sin(0.3 + r * T) - np.sin(0.3)),
                      -22.0 / r * (np.cos(0.3 + r * T) - np.cos(0.3)), 0.3 + r * T])
    err_e = np.abs(discretize(sys_, x, u, T, "euler") - exact).max()
    err_r = np.abs(discretize(sys_, x, u, T, "rk4") - exact).max()
    assert err_r < 1e-3 * err_e


@pytest.mark.parametrize("system", [UAV3DOF(), FDOnlyUAV()], ids=["closed-form", "generic"])
def test_ramped_input_step_is_fourth_order_against_a_fine_integration(system):
    """``discretize(..., u_end=...)``: the input interpolated linearly over the step. The
    closed form and the generic RK4 agree, and halving the step cuts the error ~32×
    (local error O(dt⁵)) against an accurate integration of the same ramp."""
    sys_ = UAV3DOF()
    x = np.array([10.0, -5.0, 0.4])
    u0 = np.array([22.0, -0.2])
    slope = np.array([2.0, 0.55])           # input change per second
    d = np.array([1.0, -3.0])

    def fine(T: float) -> np.ndarray:
        sol = solve_ivp(lambda t, X: sys_.dynamics(X, u0 + slope * t, d), (0.0, T), x,
                        rtol=1e-12, atol=1e-12)
        return sol.y[:, -1]

    errs = []
    for T in (1.0, 0.5):
        u_end = u0 + slope * T
        got = discretize(system, x, u0, T, "rk4", d, u_end=u_end)
        np.testing.assert_allclose(got, discretize(UAV3DOF(), x, u0, T, "rk4", d, u_end=u_end),
                                   rtol=EXACT, atol=EXACT)
        errs.append(np.abs(got - fine(T)).max())
    held = np.abs(discretize(system, x, u0, 1.0, "rk4", d) - fine(1.0)).max()
    assert errs[0] < 1e-2 * held            # the hold's error is what "linear" removes
    assert errs[1] < errs[0] / 16.0
    # a held input is the special case u_end = u
    np.testing.assert_allclose(discretize(system, x, u0, 0.5, "rk4", d, u_end=u0),
                               discretize(system, x, u0, 0.5, "rk4", d), rtol=EXACT, atol=EXACT)
    with pytest.raises(ScenarioError, match="u_end"):
        discretize(system, x, u0, 0.5, "rk4", d, u_end=np.zeros(3))


def test_wind_jacobian_is_dt_times_identity_on_position():
    sys_ = UAV3DOF()
    x, u = _points(np.random.default_rng(2), 5)
    for method in ("euler", "rk4"):
        E = wind_jacobian(sys_, x, u, 0.3, method)
        np.testing.assert_allclose(E, np.broadcast_to([[0.3, 0], [0, 0.3], [0, 0]], E.shape), atol=1e-9)


def test_bad_method_and_step_are_scenario_errors():
    sys_ = UAV3DOF()
    with pytest.raises(ScenarioError, match="method"):
        discretize(sys_, np.zeros(3), np.array([20.0, 0.0]), 0.1, "midpoint")
    with pytest.raises(ScenarioError, match="dt"):
        discretize(sys_, np.zeros(3), np.array([20.0, 0.0]), -0.1)


def test_air_relative_reference_flies_the_ground_velocity():
    traj = sine_reference()
    t = np.linspace(traj.t0, traj.tf - 1.0, 50)
    w = np.array([2.0, -5.0])
    x, u = air_relative_reference(traj.system, traj.flags(t, 2), w, traj.state(t))
    ground = u[:, :1] * np.column_stack([np.cos(x[:, 2]), np.sin(x[:, 2])]) + w
    np.testing.assert_allclose(ground, traj.flat(t, 1), atol=1e-9)
    # heading stays on the branch of the no-wind reference
    assert np.all(np.abs(x[:, 2] - traj.state(t)[:, 2]) < 0.5)
    # and the bank gives the air-relative turn rate: Ψ̇ = g tan Φ / v_a
    dt = 1e-4
    x2, _ = air_relative_reference(traj.system, traj.flags(t + dt, 2), w, traj.state(t + dt))
    np.testing.assert_allclose((x2[:, 2] - x[:, 2]) / dt, 9.81 * np.tan(u[:, 1]) / u[:, 0], atol=1e-4)


class TestTable:
    def test_points_equidistant_in_arc_length_and_models_exact_at_points(self):
        traj = sine_reference()
        tab = LinearizationTable(traj, 25, 0.25, "rk4")
        np.testing.assert_allclose(np.diff(traj.arc_length(tab.times)), traj.length / 24, rtol=1e-6)
        assert tab.times[0] == pytest.approx(traj.t0) and tab.times[-1] == pytest.approx(traj.tf)
        lin = np.einsum("nij,nj->ni", tab.A, tab.x) + np.einsum("nij,nj->ni", tab.B, tab.u) + tab.d
        np.testing.assert_allclose(lin, discretize(traj.system, tab.x, tab.u, 0.25, "rk4"), atol=1e-9)

    def test_wind_enters_the_affine_term(self):
        traj = sine_reference()
        tab = LinearizationTable(traj, 10, 0.2, "euler")
        w = np.array([1.0, -3.0])
        np.testing.assert_allclose(tab.affine(np.arange(10), w) - tab.d, np.tile([0.2, -0.6, 0.0], (10, 1)),
                                   atol=1e-9)
        tab.rebuild(w)
        lin = np.einsum("nij,nj->ni", tab.A, tab.x) + np.einsum("nij,nj->ni", tab.B, tab.u) + tab.d
        np.testing.assert_allclose(lin, discretize(traj.system, tab.x, tab.u, 0.2, "euler", w), atol=1e-9)

    def test_voronoi_selection_and_heading_wrap(self):
        traj = sine_reference()
        tab = LinearizationTable(traj, 40, 0.1)
        j = np.arange(40)
        np.testing.assert_array_equal(tab.select(tab.x, tab.u), j)
        xw = tab.x.copy()
        xw[:, 2] += 2 * np.pi * np.array([-1, 1] * 20)
        np.testing.assert_array_equal(tab.select(xw, tab.u), j)
        # brute-force nearest neighbour in the documented feature space
        rng = np.random.default_rng(3)
        xq = tab.x[rng.integers(0, 40, 200)] + rng.normal(0, [30, 30, 0.5], (200, 3))
        uq = tab.u[rng.integers(0, 40, 200)] + rng.normal(0, [1.0, 0.05], (200, 2))
        f = lambda x, u: np.column_stack([x[:, 0], x[:, 1], 50 * np.cos(x[:, 2]), 50 * np.sin(x[:, 2]),
                                          2 * u[:, 0], 50 * u[:, 1]])
        dist = np.linalg.norm(f(xq, uq)[:, None, :] - f(tab.x, tab.u)[None, :, :], axis=2)
        np.testing.assert_array_equal(tab.select(xq, uq), np.argmin(dist, axis=1))
        assert [tab.select_one(a, b) for a, b in zip(xq, uq)] == list(np.argmin(dist, axis=1))

    def test_branch_shift_keeps_the_model_exact_on_another_branch(self):
        traj = sine_reference()
        tab = LinearizationTable(traj, 10, 0.3, "rk4")
        j = np.arange(10)
        xs = tab.x + np.array([0.0, 0.0, 2 * np.pi])
        lin = (np.einsum("nij,nj->ni", tab.A, xs) + np.einsum("nij,nj->ni", tab.B, tab.u) + tab.d
               + tab.branch_shift(j, xs))
        np.testing.assert_allclose(lin, discretize(traj.system, xs, tab.u, 0.3, "rk4"), atol=1e-9)

    def test_error_bound_shrinks_with_more_points(self):
        traj = sine_reference()
        box = dict(radius_x=[5.0, 5.0, 0.02], radius_u=[0.5, 0.01])
        coarse = LinearizationTable(traj, 5, 0.5).error_bounds(200, **box)
        fine = LinearizationTable(traj, 40, 0.5).error_bounds(200, **box)
        assert np.all(coarse.samples > 0)
        assert np.nanmax(fine.max_norm) < 0.2 * np.nanmax(coarse.max_norm)
        assert np.all(fine.max_abs[np.isfinite(fine.max_norm)] >= 0)
        # the residual vanishes at the linearization points themselves
        tab = LinearizationTable(traj, 8, 0.5)
        np.testing.assert_allclose(tab.residual(np.arange(8), tab.x, tab.u), 0.0, atol=1e-9)

    def test_bad_arguments(self):
        traj = sine_reference()
        with pytest.raises(ScenarioError, match="n_lin"):
            LinearizationTable(traj, 0)
        with pytest.raises(ScenarioError, match="method"):
            LinearizationTable(traj, 5, 0.1, "leapfrog")
        with pytest.raises(ScenarioError, match="state_scale"):
            LinearizationTable(traj, 5, 0.1, state_scale=[1, 1])


def test_select_one_with_a_hint_is_the_global_nearest_cell():
    """The local test of select_one (previous cell's neighbours first) never changes the
    answer of the KD-tree, whatever the hint, near the path or far from it."""
    traj = sine_reference()
    tab = LinearizationTable(traj, 80, 0.5, "rk4")
    rng = np.random.default_rng(4)
    t = rng.uniform(traj.t0, traj.tf, 300)
    x, u = traj.state_input(t)
    x = x + rng.normal(0.0, 1.0, x.shape) * rng.choice([0.1, 3.0, 60.0], (300, 1))
    u = u + rng.normal(0.0, 0.05, u.shape)
    want = tab.select(x, u)
    local = 0
    for i in range(300):
        for hint in (int(want[i]), int(rng.integers(0, 80)), None):
            assert tab.select_one(x[i], u[i], hint) == want[i]
        j = int(want[i])
        f = tab.features(x[i], u[i])[0]
        local += np.linalg.norm(tab._feats[j] - f) <= 0.5 * tab._nbr_r[j]
    assert local > 50                      # the local test does decide many of them


def test_dare_batch_matches_scipy():
    traj = sine_reference()
    tab = LinearizationTable(traj, 6, 0.5, "rk4")
    Q = np.diag([100.0, 100.0, 0.1])
    R = np.diag([1e6, 1e5])
    P = dare_batch(tab.A, tab.B, Q, R)
    for j in range(6):
        ref = solve_discrete_are(tab.A[j], tab.B[j], Q, R)
        np.testing.assert_allclose(P[j], ref, rtol=1e-8, atol=1e-8 * np.abs(ref).max())
