"""The sparse OSQP MPC core and the tracking controller's building blocks."""

from __future__ import annotations

import numpy as np
import osqp
import pytest
from scipy.interpolate import make_interp_spline

from flatmpc.control.base import SolverStatus
from flatmpc.errors import ScenarioError
from flatmpc.settings.limits import Limits
from flatmpc.control.mpc.discretize import air_relative_reference
from flatmpc.control.mpc import LinearMPC, MPCSolution, Problem, ReferenceSampler, WindEstimator, WindTiming
from flatmpc.sim.plant import UAV3DOFPlant
from flatmpc.planning.trajectory import Trajectory
from flatmpc.settings.wind import Wind


def sine_reference(duration: float = 60.0, v: float = 20.0, amp: float = 100.0,
                   om: float = 0.1) -> Trajectory:
    """Degree-5 spline through ``(v t, amp sin(om t))``: gentle turns both ways."""
    t = np.linspace(0.0, duration, int(duration) + 1)
    z = np.column_stack([v * t, amp * np.sin(om * t)])
    bc0 = [(1, [v, amp * om]), (2, [0.0, 0.0])]
    bc1 = [(1, [v, amp * om * np.cos(om * duration)]), (2, [0.0, -amp * om**2 * np.sin(om * duration)])]
    return Trajectory(make_interp_spline(t, z, k=5, bc_type=(bc0, bc1)), altitude=100.0)


TIGHT = {"eps_abs": 1e-10, "eps_rel": 1e-10, "polishing": True, "max_iter": 200000}
LQ_TOL = 1e-6      # OSQP (tight) vs the dense KKT solution
CON_TOL = 1e-4     # constraint residuals at OSQP tolerances of 1e-5


def random_problem(rng, N=6, nx=3, nu=2):
    A = np.eye(nx) + 0.1 * rng.normal(size=(N, nx, nx))
    B = rng.normal(size=(N, nx, nu))
    d = rng.normal(size=(N, nx))
    xr = rng.normal(size=(N + 1, nx))
    ur = rng.normal(size=(N, nu))
    x0 = xr[0] + 0.3 * rng.normal(size=nx)
    Q = rng.uniform(0.5, 5.0, nx)
    R = rng.uniform(0.5, 5.0, nu)
    M = rng.normal(size=(nx, nx))
    P = M @ M.T + np.eye(nx)
    return A, B, d, xr, ur, x0, Q, R, P


def dense_lq(A, B, d, xr, ur, x0, Q, R, P, S=None, S1=None, u_prev=None, deviation=False,
             steps_first=1.0):
    """Equality-constrained QP solved through its KKT system (independent of the MPC).

    ``deviation``: the rate terms penalise the moves' departure from the reference's
    (the first move's from ``(ur[1] − ur[0]) / steps_first``)."""
    N, nx, nu = B.shape
    nz = N * nx + N * nu
    H = np.zeros((nz, nz))
    for k in range(N - 1):
        H[k * nx:(k + 1) * nx, k * nx:(k + 1) * nx] = 2 * np.diag(Q)
    H[(N - 1) * nx:N * nx, (N - 1) * nx:N * nx] = 2 * P
    for k in range(N):
        o = N * nx + k * nu
        H[o:o + nu, o:o + nu] = 2 * np.diag(R)
    zr = np.concatenate([xr[1:].ravel(), ur.ravel()])
    g = -H @ zr
    if S is not None:       # Σ ‖u_k − u_{k−1} − m_k‖²_S + ‖u_0 − u_prev − m_0‖²_S1 as D u − e
        D = np.zeros((N * nu, nz))
        e = np.zeros(N * nu)
        w = np.zeros(N * nu)
        for k in range(N):
            for i in range(nu):
                r = k * nu + i
                D[r, N * nx + k * nu + i] = 1.0
                if k == 0:
                    e[r] = u_prev[i] + (deviation * (ur[1, i] - ur[0, i]) / steps_first)
                    w[r] = S1[i]
                else:
                    D[r, N * nx + (k - 1) * nu + i] = -1.0
                    e[r] = deviation * (ur[k, i] - ur[k - 1, i])
                    w[r] = S[i]
        H = H + 2 * D.T @ (w[:, None] * D)
        g = g - 2 * D.T @ (w * e)
    E = np.zeros((N * nx, nz))
    e = np.zeros(N * nx)
    for k in range(N):
        E[k * nx:(k + 1) * nx, k * nx:(k + 1) * nx] = np.eye(nx)
        E[k * nx:(k + 1) * nx, N * nx + k * nu:N * nx + (k + 1) * nu] = -B[k]
        if k == 0:
            e[:nx] = A[0] @ x0 + d[0]
        else:
            E[k * nx:(k + 1) * nx, (k - 1) * nx:k * nx] = -A[k]
            e[k * nx:(k + 1) * nx] = d[k]
    K = np.block([[H, E.T], [E, np.zeros((N * nx, N * nx))]])
    sol = np.linalg.solve(K, np.concatenate([-g, e]))
    return sol[:N * nx].reshape(N, nx), sol[N * nx:nz].reshape(N, nu)


def test_without_active_constraints_equals_the_finite_horizon_lq_solution():
    rng = np.random.default_rng(0)
    for _ in range(5):
        A, B, d, xr, ur, x0, Q, R, P = random_problem(rng)
        mpc = LinearMPC(3, 2, 6, Q, R, [-1e3, -1e3], [1e3, 1e3], P=P, osqp_settings=TIGHT)
        sol = mpc.solve(x0, ur[0], A, B, d, xr, ur)
        X, U = dense_lq(A, B, d, xr, ur, x0, Q, R, P)
        assert sol.status == SolverStatus.OK
        np.testing.assert_allclose(sol.u, U, atol=LQ_TOL)
        np.testing.assert_allclose(sol.x[1:], X, atol=LQ_TOL)
        np.testing.assert_allclose(sol.x[0], x0, atol=0)


@pytest.mark.parametrize("form", ["absolute", "deviation"])
def test_input_rate_penalty_equals_the_dense_solution(form):
    rng = np.random.default_rng(11)
    for steps_first in (1.0, 50.0):
        A, B, d, xr, ur, x0, Q, R, P = random_problem(rng)
        S, S1 = rng.uniform(0.5, 5, 2), rng.uniform(0.5, 5, 2)
        u_prev = rng.normal(size=2)
        mpc = LinearMPC(3, 2, 6, Q, R, [-1e3] * 2, [1e3] * 2, P=P, du_weight=S, du_weight_first=S1,
                        rate_penalty=form, steps_per_stage=steps_first, osqp_settings=TIGHT)
        sol = mpc.solve(x0, u_prev, A, B, d, xr, ur)
        X, U = dense_lq(A, B, d, xr, ur, x0, Q, R, P, S, S1, u_prev,
                        deviation=form == "deviation", steps_first=steps_first)
        np.testing.assert_allclose(sol.u, U, atol=LQ_TOL)
        np.testing.assert_allclose(sol.x[1:], X, atol=LQ_TOL)


@pytest.mark.parametrize("form", ["absolute", "deviation"])
def test_objective_is_the_qp_cost_and_its_minimum(form):
    """LinearMPC.objective (what the speed mode compares) is the cost the QP minimises:
    equal to the cost written out by hand, and larger for any other feasible plan."""
    rng = np.random.default_rng(3)
    A, B, d, xr, ur, x0, Q, R, P = random_problem(rng)
    S, S1 = rng.uniform(0.5, 5, 2), rng.uniform(0.5, 5, 2)
    u_prev = rng.normal(size=2)
    mpc = LinearMPC(3, 2, 6, Q, R, [-1e3] * 2, [1e3] * 2, P=P, du_weight=S, du_weight_first=S1,
                    rate_penalty=form, steps_per_stage=2.0, osqp_settings=TIGHT)
    sol = mpc.solve(x0, u_prev, A, B, d, xr, ur)

    def by_hand(u):
        x = [x0]
        for k in range(6):
            x.append(A[k] @ x[k] + B[k] @ u[k] + d[k])
        ex = np.array(x[1:]) - xr[1:]
        J = sum(e @ (Q * e) for e in ex[:-1]) + ex[-1] @ P @ ex[-1]
        J += sum((uk - urk) @ (R * (uk - urk)) for uk, urk in zip(u, ur))
        dev = form == "deviation"
        m0 = u[0] - u_prev - dev * (ur[1] - ur[0]) / 2.0
        J += m0 @ (S1 * m0)
        for k in range(1, 6):
            m = u[k] - u[k - 1] - dev * (ur[k] - ur[k - 1])
            J += m @ (S * m)
        return J, np.array(x)

    J_hand, x_hand = by_hand(sol.u)
    np.testing.assert_allclose(sol.x, x_hand, atol=1e-8)
    assert mpc.objective(sol, xr, ur, u_prev) == pytest.approx(J_hand, rel=1e-10)
    for _ in range(5):          # any other plan costs more
        other = sol.u + 0.05 * rng.normal(size=sol.u.shape)
        J_other, x_other = by_hand(other)
        assert mpc.objective(MPCSolution(other, x_other, 0, 0.0), xr, ur, u_prev) \
            == pytest.approx(J_other, rel=1e-10)
        assert J_other > J_hand


def test_deviation_rate_penalty_leaves_an_exact_reference_alone():
    """Model exact along the reference, x0 on it: with the deviation form the optimum is
    the reference input itself, however hard the rate weights; the absolute form lags."""
    rng = np.random.default_rng(5)
    A, B, d, xr, ur, x0, Q, R, P = random_problem(rng)
    for k in range(6):                      # make the reference consistent with the model
        xr[k + 1] = A[k] @ xr[k] + B[k] @ ur[k] + d[k]
    u_prev = ur[0] - (ur[1] - ur[0])        # the reference's own previous move
    out = {}
    for form in ("deviation", "absolute"):
        mpc = LinearMPC(3, 2, 6, Q, R, [-1e3] * 2, [1e3] * 2, P=P, du_weight=[50.0, 50.0],
                        du_weight_first=[50.0, 50.0], rate_penalty=form, osqp_settings=TIGHT)
        out[form] = mpc.solve(xr[0], u_prev, A, B, d, xr, ur).u
    np.testing.assert_allclose(out["deviation"], ur, atol=1e-6)
    assert np.abs(out["absolute"] - ur).max() > 1e-2


def test_terminal_weight_update_and_default():
    rng = np.random.default_rng(1)
    A, B, d, xr, ur, x0, Q, R, P = random_problem(rng)
    mpc = LinearMPC(3, 2, 6, Q, R, [-1e3] * 2, [1e3] * 2, osqp_settings=TIGHT)
    X, U = dense_lq(A, B, d, xr, ur, x0, Q, R, np.diag(Q))
    np.testing.assert_allclose(mpc.solve(x0, ur[0], A, B, d, xr, ur).u, U, atol=LQ_TOL)
    X, U = dense_lq(A, B, d, xr, ur, x0, Q, R, P)
    np.testing.assert_allclose(mpc.solve(x0, ur[0], A, B, d, xr, ur, P=P).u, U, atol=LQ_TOL)
    # a new model is picked up (Ax update) without rebuilding
    A2 = A + 0.05
    X, U = dense_lq(A2, B, d, xr, ur, x0, Q, R, P)
    np.testing.assert_allclose(mpc.solve(x0, ur[0], A2, B, d, xr, ur, P=P).u, U, atol=LQ_TOL)


def _check_constraints(mpc, sol, x0, u_prev, A, B, d, tol=CON_TOL):
    u, x = sol.u, sol.x
    for k in range(mpc.N):
        np.testing.assert_allclose(x[k + 1], A[k] @ x[k] + B[k] @ u[k] + d[k], atol=tol * 10)
    assert np.all(u >= mpc.u_min - tol) and np.all(u <= mpc.u_max + tol)
    lo, hi = mpc.stage0_bounds(u_prev)
    assert np.all(u[0] >= lo) and np.all(u[0] <= hi)        # exact for the command
    du = np.abs(np.diff(u, axis=0))
    assert np.all(du <= mpc.du_stage + tol)


def test_every_solution_satisfies_its_constraints():
    rng = np.random.default_rng(2)
    for _ in range(20):
        A, B, d, xr, ur, x0, Q, R, P = random_problem(rng)
        u_prev = rng.uniform(-0.5, 0.5, 2)
        # iterations enough to converge: the constraints are checked at OSQP's tolerance
        mpc = LinearMPC(3, 2, 6, Q, R, [-0.6, -0.4], [0.6, 0.4], P=P, du_first=[0.05, 0.02],
                        du_stage=[0.2, 0.1],
                        osqp_settings={"max_iter": 4000, "eps_abs": 1e-5, "eps_rel": 1e-5})
        sol = mpc.solve(x0, u_prev, A, B, d, xr, ur)
        assert sol.status in (SolverStatus.OK, SolverStatus.INACCURATE)
        _check_constraints(mpc, sol, x0, u_prev, A, B, d)


def test_rate_limit_is_relative_to_the_clipped_previous_input_and_may_be_infinite():
    rng = np.random.default_rng(3)
    A, B, d, xr, ur, x0, Q, R, P = random_problem(rng)
    mpc = LinearMPC(3, 2, 6, Q, R, [-1, -1], [1, 1], du_first=[np.inf, 0.01])
    sol = mpc.solve(x0, np.array([5.0, 0.3]), A, B, d, xr, ur)   # u_prev outside the box
    assert -1 <= sol.u[0, 0] <= 1
    assert abs(sol.u[0, 1] - 0.3) <= 0.01 + 1e-15


def test_soft_state_box_holds_when_possible_and_never_makes_the_qp_infeasible():
    rng = np.random.default_rng(4)
    A, B, d, xr, ur, x0, Q, R, P = random_problem(rng)
    # feasible: a box the unconstrained optimum violates, reachable with the inputs
    free = LinearMPC(3, 2, 6, Q, R, [-1e3] * 2, [1e3] * 2, P=P, osqp_settings=TIGHT)
    s0 = free.solve(x0, ur[0], A, B, d, xr, ur)
    xmax = np.array([np.inf, np.inf, np.max(s0.x[1:, 2]) - 0.2])
    mpc = LinearMPC(3, 2, 6, Q, R, [-1e3] * 2, [1e3] * 2, P=P, x_max=xmax, osqp_settings=TIGHT)
    s1 = mpc.solve(x0, ur[0], A, B, d, xr, ur)
    assert s1.status == SolverStatus.OK
    assert np.all(s1.x[1:, 2] <= xmax[2] + 1e-6)
    # infeasible with the input box: still solved, violation minimised
    mpc2 = LinearMPC(3, 2, 6, Q, R, [-1e-3] * 2, [1e-3] * 2, x_min=[-1e-3, -np.inf, -np.inf],
                     x_max=[1e-3, np.inf, np.inf])
    s2 = mpc2.solve(x0 + 10.0, np.zeros(2), A, B, d, xr, ur)
    assert s2.status in (SolverStatus.OK, SolverStatus.INACCURATE, SolverStatus.MAX_ITER)
    assert np.all(np.isfinite(s2.u))


def test_heading_error_is_wrapped():
    rng = np.random.default_rng(5)
    A, B, d, xr, ur, x0, Q, R, P = random_problem(rng)
    mpc = LinearMPC(3, 2, 6, Q, R, [-1e3] * 2, [1e3] * 2, angle_states=(2,), osqp_settings=TIGHT)
    a = mpc.solve(x0, ur[0], A, B, d, xr, ur)
    x0w = x0 + np.array([0.0, 0.0, 6 * np.pi])
    b = mpc.solve(x0w, ur[0], A, B, d, xr, ur)
    np.testing.assert_allclose(a.u, b.u, atol=LQ_TOL)
    np.testing.assert_allclose(b.x[0], x0, atol=1e-12)      # on the reference's branch


def test_matrix_values_are_updated_only_when_the_model_changes(monkeypatch):
    rng = np.random.default_rng(6)
    A, B, d, xr, ur, x0, Q, R, P = random_problem(rng)
    mpc = LinearMPC(3, 2, 6, Q, R, [-1e3] * 2, [1e3] * 2)
    calls = []
    real = mpc._solver_update

    def spy(q, Px, Ax):
        calls.append([k for k, v in (("q", q), ("Px", Px), ("Ax", Ax)) if v is not None])
        real(q, Px, Ax)

    monkeypatch.setattr(mpc, "_solver_update", spy)
    mpc.solve(x0, ur[0], A, B, d, xr, ur)
    mpc.solve(x0, ur[0], A, B, d + 1.0, xr, ur)
    mpc.solve(x0, ur[0], A * 1.01, B, d, xr, ur, P=np.diag(Q))    # same P: no Px update
    mpc.solve(x0, ur[0], A * 1.01, B, d, xr, ur, P=P)
    assert calls == [["Ax"], [], ["Ax"], ["Px"]]
    # and the solution after the updates is that of a fresh problem
    fresh = LinearMPC(3, 2, 6, Q, R, [-1e3] * 2, [1e3] * 2, P=P, osqp_settings=TIGHT)
    tight = LinearMPC(3, 2, 6, Q, R, [-1e3] * 2, [1e3] * 2, osqp_settings=TIGHT)
    for args in ((A, B, d), (A * 1.01, B, d)):
        tight.solve(x0, ur[0], *args[:2], args[2], xr, ur)
    np.testing.assert_allclose(tight.solve(x0, ur[0], A * 1.01, B, d, xr, ur, P=P).u,
                               fresh.solve(x0, ur[0], A * 1.01, B, d, xr, ur).u, atol=LQ_TOL)


def _fail(n):
    """An OSQP run that stops at its iteration limit with a garbage iterate."""
    return lambda: (int(osqp.SolverStatus.OSQP_MAX_ITER_REACHED), np.full(n, np.nan), 4000,
                    "maximum iterations reached")


def test_injected_solver_failure_triggers_the_documented_fallback(monkeypatch):
    rng = np.random.default_rng(7)
    A, B, d, xr, ur, x0, Q, R, P = random_problem(rng, N=4)
    du1 = np.array([0.02, 0.01])
    mpc = LinearMPC(3, 2, 4, Q, R, [-2, -2], [2, 2], du_first=du1, du_stage=[0.5, 0.5],
                    steps_per_stage=2.0, osqp_settings={"max_iter": 4000})   # a cold start
    ok = mpc.solve(x0, ur[0], A, B, d, xr, ur)
    assert ok.status == SolverStatus.OK
    plan = ok.u.copy()
    monkeypatch.setattr(mpc, "_solver_solve", _fail(mpc.n_var))
    u_prev = ok.u[0]
    seen = []
    for _ in range(10):
        sol = mpc.solve(x0, u_prev, A, B, d, xr, ur)
        seen.append(sol.status)
        assert np.all(np.abs(sol.u[0] - u_prev) <= du1 + 1e-15)     # rate limit still holds
        assert np.all(np.isfinite(sol.u)) and np.all(np.isfinite(sol.x))
        if sol.status == SolverStatus.FALLBACK_SHIFT:
            i = int(len(seen) / 2.0)
            lo, hi = mpc.stage0_bounds(u_prev)
            np.testing.assert_allclose(sol.u[0], np.clip(plan[i], lo, hi))
        else:
            lo, hi = mpc.stage0_bounds(u_prev)
            np.testing.assert_allclose(sol.u[0], np.clip(ur[0], lo, hi))
        u_prev = sol.u[0]
    # the 4-stage plan covers 8 solves at 2 solves per stage, then the reference input
    assert seen == [SolverStatus.FALLBACK_SHIFT] * 7 + [SolverStatus.FALLBACK_REF] * 3
    assert mpc.failures == 10
    monkeypatch.undo()
    assert mpc.solve(x0, u_prev, A, B, d, xr, ur).status == SolverStatus.OK


def test_fallback_without_a_plan_uses_the_reference_input(monkeypatch):
    rng = np.random.default_rng(8)
    A, B, d, xr, ur, x0, Q, R, P = random_problem(rng)
    mpc = LinearMPC(3, 2, 6, Q, R, [-2, -2], [2, 2])
    monkeypatch.setattr(mpc, "_solver_solve", _fail(mpc.n_var))
    sol = mpc.solve(x0, ur[0], A, B, d, xr, ur)
    assert sol.status == SolverStatus.FALLBACK_REF
    np.testing.assert_allclose(sol.u[0], np.clip(ur[0], -2, 2))


def test_extra_input_without_rate_limit():
    """A third input (e.g. a speed factor) with its own box and no rate limit."""
    rng = np.random.default_rng(9)
    A, B, d, xr, ur, x0, Q, R, P = random_problem(rng, nu=3)
    mpc = LinearMPC(3, 3, 6, Q, R, [-1, -1, 0.5], [1, 1, 1.5], du_first=[0.01, 0.01, np.inf],
                    du_stage=[0.1, 0.1, np.inf])
    sol = mpc.solve(x0, np.array([0.0, 0.0, 1.0]), A, B, d, xr, ur)
    assert sol.u.shape == (6, 3)
    assert 0.5 - CON_TOL <= sol.u[:, 2].min() and sol.u[:, 2].max() <= 1.5 + CON_TOL


def test_bad_arguments_name_the_field():
    with pytest.raises(ScenarioError, match="R"):
        LinearMPC(3, 2, 5, [1, 1, 1], [1, 0], [0, 0], [1, 1])
    with pytest.raises(ScenarioError, match="u_min"):
        LinearMPC(3, 2, 5, [1, 1, 1], [1, 1], [2, 0], [1, 1])
    with pytest.raises(ScenarioError, match="horizon"):
        LinearMPC(3, 2, 0, [1, 1, 1], [1, 1], [0, 0], [1, 1])
    with pytest.raises(ScenarioError, match="P"):
        LinearMPC(3, 2, 5, [1, 1, 1], [1, 1], [0, 0], [1, 1], P=np.ones((2, 2)))


# --------------------------------------------------------------------------- helpers
def test_wind_estimator_recovers_a_steady_wind_on_the_3dof_plant():
    w = Wind.from_meteo(5.0, np.pi / 2)
    plant = UAV3DOFPlant(wind=w)
    plant.reset(np.array([0.0, 0.0, 100.0]), 0.3, 22.0)
    est = WindEstimator(1.0)
    est.reset(plant.output())
    for k in range(300):
        plant.step(np.array([22.0, 0.2 * np.sin(0.01 * k)]), 0.01)
        est.update(plant.output(), 0.01)
    np.testing.assert_allclose(est.estimate, w.vector, atol=1e-4)


def test_wind_estimator_ignores_a_repeated_measurement_at_a_rounding_step():
    """A controller re-started at the time of its next step (a replanning switch) sees
    the same measurement twice, ``dt`` ~1e-15 s apart: no wind of the vehicle's airspeed
    may come out of dividing zero displacement by that."""
    w = Wind.from_meteo(4.0, 0.0)
    plant = UAV3DOFPlant(wind=w)
    plant.reset(np.array([0.0, 0.0, 100.0]), 2.3, 24.0)
    est = WindEstimator(2.0)
    y = plant.output()
    est.reset(y)
    est.update(y, 1.7763568394002505e-15)
    for _ in range(5):
        plant.step(np.array([24.0, 0.05]), 0.01)
        est.update(plant.output(), 0.01)
    np.testing.assert_allclose(est.estimate, w.vector, atol=1e-3)


def test_wind_estimator_averages_its_first_noisy_estimates():
    """5 cm of position noise makes one raw estimate metres per second wrong; the start
    averages the raw estimates, so after 1 s the estimate is far closer than the first."""
    rng = np.random.default_rng(7)
    w = Wind.from_meteo(5.0, np.pi / 2)
    plant = UAV3DOFPlant(wind=w)
    plant.reset(np.array([0.0, 0.0, 100.0]), 0.3, 22.0)
    est = WindEstimator(2.0)

    def noisy() -> np.ndarray:
        y = plant.output()
        y[:2] += rng.normal(0.0, 0.05, 2)
        return y

    est.reset(noisy())
    errs = []
    for _ in range(100):
        plant.step(np.array([22.0, 0.1]), 0.01)
        est.update(noisy(), 0.01)
        errs.append(np.hypot(*(est.estimate - w.vector)))
    assert errs[0] > 3.0                    # the first raw estimate alone is far off
    assert errs[-1] < 1.0 and errs[-1] < errs[0] / 4.0


def test_wind_timing_keeps_the_airspeed_feasible_and_is_identity_without_wind():
    traj = sine_reference(v=23.0, amp=40.0)
    lim = Limits()
    samp = ReferenceSampler(traj, 0.05, extra=5.0)
    timing = WindTiming(samp, lim, margin=0.02)
    np.testing.assert_allclose(timing.sigma, 1.0)
    w = np.array([-5.0, 0.0])        # 5 m/s from the north: a headwind
    timing.update(w)
    tau = np.linspace(traj.t0, traj.tf, 400)
    sg, sl = timing.rate(tau)
    assert np.all(sg <= 1.0) and sg.min() < 0.9
    _, u = samp.reference(tau, w, sg, sl)
    assert np.all(u[:, 0] <= lim.airspeed_max * 0.98 + 0.02)
    np.testing.assert_allclose(u[:, 0], np.interp(tau, samp.t0 + samp.h * np.arange(samp.n),
                                                   timing.airspeed), atol=0.02)
    # the re-timed airspeed changes no faster than its share of the rate limit (in real time)
    t_of_tau = np.interp(tau, timing._tau, timing._t)
    rate = np.abs(np.diff(u[:, 0])) / np.diff(t_of_tau)
    assert rate.max() <= 0.8 * lim.airspeed_rate + 0.01
    # advancing by dt then by -dt is the identity
    t1 = timing.advance(10.0, 3.0)
    assert float(timing.advance(t1, -3.0)) == pytest.approx(10.0, abs=1e-9)


def test_reference_sampler_matches_the_trajectory_and_extends_straight():
    traj = sine_reference()
    samp = ReferenceSampler(traj, 0.01, extra=10.0)
    t = np.linspace(traj.t0, traj.tf, 77)
    x, u = samp.reference(t)
    np.testing.assert_allclose(x, traj.state(t), atol=1e-4)
    np.testing.assert_allclose(u, traj.input(t), atol=1e-4)
    xe, ue = samp.reference(np.array([traj.tf + 5.0]))
    xf = traj.state(traj.tf)[0]
    v = traj.flat(traj.tf, 1)[0]
    np.testing.assert_allclose(xe[0, :2], xf[:2] + 5.0 * v, atol=1e-6)
    assert ue[0, 1] == pytest.approx(0.0, abs=1e-12)
    xw, _ = samp.reference(t, np.array([1.0, 2.0]))
    x2, _ = air_relative_reference(traj.system, traj.flags(t, 2), np.array([1.0, 2.0]), traj.state(t))
    np.testing.assert_allclose(xw, x2, atol=1e-4)


def test_problem_sizes_its_weights_from_the_system():
    """The QP description takes its dimensions from the FlatSystem and names the setting
    whose length does not match."""
    import dataclasses

    from flatmpc.models.uav3dof import UAV3DOF
    from flatmpc.settings.controller import ControllerSettings

    s = ControllerSettings()
    p = Problem(UAV3DOF(), Limits(), s)
    assert (p.n_x, p.n_u, p.n_qp_inputs) == (3, 2, 2)
    assert p.qp(5).n_var == 5 * (3 + 2)
    assert Problem(UAV3DOF(), Limits(), s, alpha_column="taylor").qp(4).n_u == 3

    class FourStates(UAV3DOF):
        n_x = 4

    with pytest.raises(ScenarioError, match=r"controller\.Q: expected 4 weights .*FourStates.*got 3"):
        Problem(FourStates(), Limits(), s)
    with pytest.raises(ScenarioError, match="alpha_weight"):
        Problem(UAV3DOF(), Limits(), dataclasses.replace(s, alpha_weight=0.0), alpha_column="taylor")


def _drift_measurements(wind_of_t, n=3000, dt=0.01, noise=0.0, seed=0):
    """Straight flight at 20 m/s heading north-east through ``wind_of_t(t)``: positions
    integrated exactly, with optional position noise."""
    rng = np.random.default_rng(seed)
    psi, va = 0.7, 20.0
    p = np.zeros(2)
    ys = []
    for k in range(n):
        y = np.array([p[0], p[1], psi, 150.0, va, 0.0])
        y[:2] += noise * rng.standard_normal(2)
        ys.append(y)
        p = p + dt * (va * np.array([np.cos(psi), np.sin(psi)]) + wind_of_t(k * dt))
    return ys


def test_gust_observer_stays_stable_when_stepped_slowly():
    """A 0.05 s observer stepped every 0.25 s (a controller called at 4 Hz): it diverged
    (overflow after a few hundred steps) before ``ω Te`` was capped; now it converges to
    the steady wind."""
    mean = np.array([1.0, -3.0])
    ys = _drift_measurements(lambda t: mean, n=400, dt=0.25)
    est = WindEstimator(30.0, 0.05)
    est.reset(ys[0], np.zeros(2))          # starts 3.2 m/s off
    for y in ys[1:]:
        est.update(y, 0.25)
    assert np.all(np.isfinite(est.current))
    np.testing.assert_allclose(est.current, mean, atol=1e-6)


def test_kalman_gust_time_constant_is_the_best_observer_of_a_random_walk_wind():
    """A wind that is a random walk of Dryden moderate's intensity (``q = 2σ²V/L``),
    positions with 5 cm of noise: the observer at the Kalman time constant estimates the
    current wind better than at half or twice it; without noise it is the floor."""
    from flatmpc.control.wind_estimator import MIN_GUST_TIME_CONSTANT, kalman_gust_time_constant

    dt, n, sp = 0.01, 20000, 0.05
    sigma, L, V = 2.12, 200.0, 20.0
    tau = kalman_gust_time_constant(sp, dt, sigma, L, V)
    assert tau == pytest.approx((sp * sp * dt / (2 * sigma**2 * V / L)) ** 0.25)
    assert MIN_GUST_TIME_CONSTANT < tau < 0.1
    assert kalman_gust_time_constant(0.0, dt, sigma, L, V) == MIN_GUST_TIME_CONSTANT
    rng = np.random.default_rng(3)
    q = 2 * sigma**2 * V / L
    w = np.cumsum(np.sqrt(q * dt) * rng.standard_normal((n, 2)), axis=0)
    ys = _drift_measurements(lambda t: w[int(round(t / dt))], n=n, dt=dt, noise=sp, seed=4)
    err = {}
    for f in (0.5, 1.0, 2.0):
        est = WindEstimator(30.0, f * tau)
        est.reset(ys[0], w[0])
        e = []
        for k, y in enumerate(ys[1:], start=1):
            est.update(y, dt)
            e.append(est.current - w[k - 1])     # the wind that moved the vehicle to y
        err[f] = float(np.sqrt(np.mean(np.square(e[1000:]))))
    assert err[1.0] < err[0.5] and err[1.0] < err[2.0], err
    for bad in (-0.1, float("nan")):
        with pytest.raises(ScenarioError, match="position_noise_m"):
            kalman_gust_time_constant(bad, dt, sigma, L, V)
    with pytest.raises(ScenarioError, match="scale_length: expected a finite number > 0"):
        kalman_gust_time_constant(sp, dt, sigma, 0.0, V)


def test_gust_filter_auto_is_resolved_from_the_position_noise(paper_scenario, paper_trajectory):
    """``gust_filter_s = "auto"``: the floor without noise, the Kalman value with it;
    a number is kept, and anything else is named."""
    import dataclasses as dc

    from flatmpc.control.identify import identify
    from flatmpc.control.wind_estimator import MIN_GUST_TIME_CONSTANT

    assert paper_scenario.controller.gust_filter_s == "auto"
    sc = identify(paper_scenario, paper_trajectory)
    assert sc.controller.gust_filter_s == MIN_GUST_TIME_CONSTANT
    noisy = paper_scenario.with_(simulation=dc.replace(
        paper_scenario.simulation, noise_std=(0.05, 0.05, 1e-3, 0.05, 0.02, 5e-4)))
    g = identify(noisy, paper_trajectory).controller.gust_filter_s
    assert 0.09 < g < 0.11
    fixed = dc.replace(paper_scenario.controller, gust_filter_s=0.2)
    assert identify(paper_scenario.with_(controller=fixed),
                      paper_trajectory).controller.gust_filter_s == 0.2
    for bad in ("fast", 0.0, -1.0):
        with pytest.raises(ScenarioError, match="controller.gust_filter_s"):
            dc.replace(paper_scenario.controller, gust_filter_s=bad)


def test_wind_estimator_separates_a_gust_from_the_mean():
    """Mean 4 m/s from the north, a 2 m/s gust from the east from 10 to 13 s: the current
    wind takes the gust within a second and drops it as fast, the 30 s mean barely moves;
    with 5 cm of position noise the current wind's noise stays near 0.1 m/s (the α-β
    observer)."""
    mean = np.array([-4.0, 0.0])
    gust = np.array([0.0, -2.0])
    ys = _drift_measurements(lambda t: mean + (gust if 10.0 <= t < 13.0 else 0.0))
    est = WindEstimator(30.0, 0.1)
    est.reset(ys[0])
    cur, avg = [], []
    for y in ys[1:]:
        est.update(y, 0.01)
        cur.append(est.current.copy())
        avg.append(est.estimate.copy())
    cur, avg = np.array(cur), np.array(avg)
    np.testing.assert_allclose(cur[900], mean, atol=1e-6)          # before the gust: exact
    np.testing.assert_allclose(cur[1100:1300].mean(axis=0), mean + gust, atol=0.02)
    np.testing.assert_allclose(cur[1400:].mean(axis=0), mean, atol=0.02)
    assert np.abs(avg[1300] - mean).max() < 0.5                       # the mean: slow
    noisy = _drift_measurements(lambda t: mean, noise=0.05, seed=1)
    est = WindEstimator(30.0, 0.1)
    est.reset(noisy[0])
    cur = np.array([est.update(y, 0.01) is not None and est.current.copy() for y in noisy[1:]])
    assert cur[500:].std(axis=0).max() < 0.15
    assert np.abs(cur[500:].mean(axis=0) - mean).max() < 0.05


def test_turn_gain_map_keeps_commands_inside_the_limits():
    """The QP's bank limits for a gain k map back onto the command's box and rate."""
    from flatmpc.control.mpc.turn_gain import TurnGain

    for k in (0.85, 0.94, 1.0, 1.1, 1.2):
        tg = TurnGain(9.81, fixed=k)
        bank, rate = tg.plan_limits(0.436, 0.04)
        assert tg.to_command(bank) == pytest.approx(0.436, abs=1e-12)
        phis = np.linspace(-bank, bank, 2001)
        cmd = np.array([tg.to_command(p) for p in phis])
        assert np.abs(cmd).max() <= 0.436 + 1e-12
        slope = np.abs(np.diff(cmd) / np.diff(phis))        # dΦ/dΦ_p
        assert slope.max() * rate <= 0.04 * (1 + 1e-6)       # planned rate → command rate
        for p in phis[::97]:
            assert tg.to_plan(tg.to_command(p)) == pytest.approx(p, abs=1e-12)
    with pytest.raises(ScenarioError, match="turn_gain"):
        TurnGain(9.81, fixed=3.0)


def test_turn_gain_estimate_is_exact_on_the_model():
    """Measurements of the model itself (Ψ̇ = g tan Φ / v_a) give k = 1; a vehicle turning
    at 0.9 of it gives 0.9."""
    from flatmpc.control.mpc.turn_gain import TurnGain

    for k_true in (1.0, 0.9):
        tg = TurnGain(9.81, time_constant=30.0, tol=1e-4)
        psi, dt = 0.0, 0.01
        tg.reset(np.array([0, 0, psi, 150, 25.0, 0.0]))
        for i in range(6000):
            phi = 0.3 * np.sin(0.05 * i * dt)
            psi += dt * k_true * 9.81 * np.tan(phi) / 25.0
            tg.update(np.array([0, 0, psi, 150, 25.0, phi]), dt)
        assert tg.estimate == pytest.approx(k_true, abs=0.01)


def test_reset_restores_the_adapted_step_size(paper_scenario, paper_trajectory):
    """OSQP adapts its step size ρ during a run; a reset restores the set-up ρ, so a run
    after a reset solves as a new controller's first run does (the compiled controller,
    whose state is static, flies a campaign's flights one after another)."""
    from flatmpc.control.modes import make_controller

    sc, tr = paper_scenario, paper_trajectory
    z = tr.flat(np.array([tr.t0 + 40.0]))[0]
    y_far = np.array([z[0] + 150.0, z[1], 2.0, 150.0, 20.0, 0.0])   # 150 m off: hard QPs
    u0 = np.array([20.0, 0.0])

    def first_commands(c, n=5):
        c.reset(tr.t0, y_far, u0)
        return np.array([c.step(tr.t0 + k * sc.controller.Te, y_far) for k in range(n)])

    c = make_controller("path", sc, tr)
    rho0 = c.mpc._rho0
    first = first_commands(c)
    for k in range(400):                       # the capture's QPs adapt ρ
        c.step(tr.t0 + (5 + k) * sc.controller.Te, y_far)
    assert c.mpc._rho() != rho0
    again = first_commands(c)
    # equal to rounding (the KKT factor is rebuilt for ρ; before: 7.5e-4 rad of bank apart)
    np.testing.assert_allclose(again, first, rtol=0.0, atol=1e-10)


def test_the_standalone_qp_defaults_are_the_controller_settings_defaults():
    """LinearMPC has OSQP defaults of its own (it is usable without a scenario); they are
    the documented defaults of ``controller.osqp_*``, which the C export also carries."""
    from flatmpc.control.mpc import DEFAULT_OSQP
    from flatmpc.settings.controller import ControllerSettings

    s = ControllerSettings()
    assert DEFAULT_OSQP["max_iter"] == s.osqp_max_iter
    assert DEFAULT_OSQP["check_termination"] == s.osqp_check_termination
