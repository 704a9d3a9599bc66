"""The QP condensed and solved by DAQP (``controller.qp_solver = "daqp"``) against OSQP on
the same description, solved to high accuracy: the same plan, with constraints active."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import flatmpc as fm
from flatmpc.control.mpc.qp import LinearMPC
from flatmpc.errors import ScenarioError

#: OSQP solved to a tight tolerance and polished: the reference solution.
TIGHT_OSQP = {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 200_000, "polishing": True,
              "check_termination": 1}
#: Plans of the two solvers agree to this (inputs, states in their units).
TOL_PLAN = 1e-6
#: Their multipliers (in the QP's scaled units, of order 1e-2 to 1) agree to this.
TOL_DUAL = 1e-6


def _pair(**kw):
    base = dict(n_x=3, n_u=2, horizon=8, Q=[10.0, 10.0, 1.0], R=[1.0, 5.0],
                u_min=[-1.0, -0.4], u_max=[1.0, 0.4], du_first=[0.3, 0.1],
                du_stage=[0.25, 0.08], du_weight=[0.5, 2.0], du_weight_first=[0.5, 2.0],
                angle_states=(2,))
    base.update(kw)
    return (LinearMPC(**base, qp_solver="daqp"),
            LinearMPC(**base, osqp_settings=TIGHT_OSQP, qp_solver="osqp"))


def _problem(rng, N, nx=3, nu=2):
    A = np.eye(nx) + 0.1 * rng.standard_normal((N, nx, nx))
    B = 0.3 * rng.standard_normal((N, nx, nu))
    d = 0.05 * rng.standard_normal((N, nx))
    x_ref = np.cumsum(0.2 * rng.standard_normal((N + 1, nx)), axis=0)
    u_ref = 0.2 * rng.standard_normal((N, nu))
    x0 = x_ref[0] + rng.normal(0.0, 1.5, nx)
    return x0, A, B, d, x_ref, u_ref


@pytest.mark.parametrize("seed", range(6))
def test_condensed_daqp_solves_the_qp_osqp_solves(seed):
    rng = np.random.default_rng(seed)
    dq, oq = _pair()
    x0, A, B, d, x_ref, u_ref = _problem(rng, dq.N)
    u_prev = rng.normal(0.0, 0.2, 2)
    a = dq.solve(x0, u_prev, A, B, d, x_ref, u_ref)
    b = oq.solve(x0, u_prev, A, B, d, x_ref, u_ref)
    assert a.status == fm.SolverStatus.OK and b.status == fm.SolverStatus.OK
    np.testing.assert_allclose(a.u, b.u, atol=TOL_PLAN)
    np.testing.assert_allclose(a.x, b.x, atol=TOL_PLAN)
    assert dq.objective(a, x_ref, u_ref, u_prev) == pytest.approx(
        oq.objective(b, x_ref, u_ref, u_prev), rel=1e-8, abs=1e-10)
    # the full QP's multipliers (dynamics rows recovered from the eliminated states)
    np.testing.assert_allclose(dq.iterate()[1], oq.iterate()[1], atol=TOL_DUAL)


def test_active_limits_and_soft_state_bounds_are_the_same(seed=11):
    """A start far off makes the box, the rate limits and the softened state bounds
    active; the two solvers still agree, and the next step (a new model) too."""
    rng = np.random.default_rng(seed)
    dq, oq = _pair(x_min=[-2.0, -np.inf, -np.inf], x_max=[2.0, np.inf, np.inf])
    x0, A, B, d, x_ref, u_ref = _problem(rng, dq.N)
    x0 = x_ref[0] + np.array([6.0, -5.0, 0.5])
    u_prev = np.zeros(2)
    for _ in range(2):
        a = dq.solve(x0, u_prev, A, B, d, x_ref, u_ref)
        b = oq.solve(x0, u_prev, A, B, d, x_ref, u_ref)
        np.testing.assert_allclose(a.u, b.u, atol=TOL_PLAN)
        np.testing.assert_allclose(a.x, b.x, atol=TOL_PLAN)
        du = np.diff(np.vstack([u_prev, a.u]), axis=0)
        assert np.any(np.isclose(np.abs(a.u), [1.0, 0.4]) | np.isclose(np.abs(du), [0.3, 0.1]))
        A = A + 0.02 * rng.standard_normal(A.shape)            # a new cell's model
        u_prev = a.u[0]


@pytest.mark.slow
def test_a_flight_with_daqp_is_the_flight_with_an_exact_osqp(paper_scenario, paper_trajectory):
    sc = paper_scenario.with_(simulation=fm.SimulationSettings(wind=fm.Wind(0.0, -5.0)),
                              controller=dataclasses.replace(paper_scenario.controller,
                                                             qp_solver="daqp"))
    res, m = fm.run_case(sc, paper_trajectory, "path")
    ref, m_ref = fm.run_case(sc.with_(controller=dataclasses.replace(
        sc.controller, qp_solver="osqp", osqp_max_iter=100_000, osqp_check_termination=1)),
        paper_trajectory, "path")
    assert m.completed and m_ref.completed and m.solver_failures == 0
    n = min(res.t.size, ref.t.size)
    assert np.abs(res.y[:n, :2] - ref.y[:n, :2]).max() < 1e-3
    assert m.path_error_rms_m == pytest.approx(m_ref.path_error_rms_m, rel=0.02)


@pytest.mark.slow
@pytest.mark.parametrize("search", ["probes", "gradient"])
def test_the_speed_search_flies_on_daqp(paper_scenario, paper_trajectory, search):
    """The α search's probes and its envelope-theorem gradient (the QP's multipliers)
    work on DAQP as on OSQP: the same flight to a fraction of its error."""
    from flatmpc.control.mpc import PathSettings, SpeedMPC
    from tests._model import on_3dof

    wind = fm.Wind(0.0, -5.0)
    out = {}
    for solver in ("daqp", "osqp"):
        s = dataclasses.replace(on_3dof(paper_scenario.controller), qp_solver=solver)
        if solver == "osqp":
            s = dataclasses.replace(s, osqp_max_iter=100_000, osqp_check_termination=1)
        ctrl = SpeedMPC(paper_trajectory, paper_scenario.limits, s,
                        path=PathSettings(alpha_search=search))
        res = fm.simulate(paper_trajectory, ctrl, fm.UAV3DOFPlant(wind), s.Te,
                          t_end=paper_trajectory.t0 + 40.0)
        out[solver] = (res, fm.compute_metrics(res, paper_trajectory, paper_scenario.limits))
    (rd, md), (ro, mo) = out["daqp"], out["osqp"]
    assert md.solver_failures == 0 and np.all(np.isfinite(rd.alpha))
    n = min(rd.t.size, ro.t.size)
    assert np.abs(rd.alpha[:n] - ro.alpha[:n]).max() < 1e-2
    assert md.path_error_rms_m == pytest.approx(mo.path_error_rms_m, rel=0.05, abs=1e-3)


def test_an_unknown_qp_solver_is_refused_by_name():
    with pytest.raises(ScenarioError, match="controller.qp_solver: expected 'daqp' or 'osqp'"):
        fm.ControllerSettings(qp_solver="qpoases")
