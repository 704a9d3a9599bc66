"""The position weight in the frame of the path (``controller.Q_frame = "path"``): the QP
with a non-diagonal stage weight, the weight of every cell, and the gusty 6-DOF flight
it improves."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flatmpc.errors import ScenarioError
from flatmpc.control.mpc.discretize import dare_batch
from flatmpc.control.mpc import PathMPC
from flatmpc.control.mpc.qp import LinearMPC
from flatmpc.sim.runner import run_case
from flatmpc.settings.controller import ControllerSettings
from flatmpc.settings.wind import parse_wind
from tests._model import on_3dof


def _rot(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def _planar_qp(theta: float, Q_stage: np.ndarray | None, coupled) -> tuple[LinearMPC, np.ndarray]:
    """A 2-D point moved by its velocity input, in axes rotated by ``theta``: the same
    problem in every frame when the weights rotate with it (the boxes are far away)."""
    N = 8
    R2 = _rot(theta)
    mpc = LinearMPC(2, 2, N, [1.0, 1.0], [0.5, 0.5], [-1e3, -1e3], [1e3, 1e3],
                    coupled_states=coupled, osqp_settings={"eps_abs": 1e-10, "eps_rel": 1e-10,
                                                           "max_iter": 20000})
    A = np.broadcast_to(np.eye(2), (N, 2, 2)).copy()
    B = np.broadcast_to(0.1 * np.eye(2), (N, 2, 2)).copy()
    x0 = R2 @ np.array([3.0, -2.0])
    # the terminal weight rotated as well
    P = R2 @ np.diag([4.0, 40.0]) @ R2.T
    sol = mpc.solve(x0, np.zeros(2), A, B, np.zeros((N, 2)), np.zeros((N + 1, 2)),
                    np.zeros((N, 2)), P=P, Q_stage=Q_stage)
    return mpc, R2.T @ sol.x.T


def test_a_rotated_weight_gives_the_rotated_plan():
    """Without coupling the weight is diag(1, 1); with Q = Rᵀ diag(1, 30) R the plan is the
    plan of the unrotated problem with diag(1, 30), rotated: the off-diagonal entries sit
    where OSQP reads them."""
    qa, qc = 1.0, 30.0
    _, ref = _planar_qp(0.0, np.diag([qa, qc]), ())
    theta = 0.7
    R2 = _rot(theta)
    mpc, got = _planar_qp(theta, R2 @ np.diag([qa, qc]) @ R2.T, ((0, 1),))
    np.testing.assert_allclose(got, ref, atol=1e-6)
    # an isotropic weight would give another plan: the test can tell them apart
    _, iso = _planar_qp(theta, np.eye(2), ((0, 1),))
    assert np.max(np.abs(iso - ref)) > 1e-2
    with pytest.raises(ScenarioError, match="coupled_states"):
        LinearMPC(2, 2, 3, [1.0, 1.0], [1.0, 1.0], [-1, -1], [1, 1], coupled_states=((0, 0),))


def test_the_weight_of_every_cell_is_along_and_across_its_ground_track(paper_scenario,
                                                                       paper_trajectory):
    s = dataclasses.replace(paper_scenario.controller, Q=(10.0, 300.0, 0.1), Q_frame="path")
    c = PathMPC(paper_trajectory, paper_scenario.limits, on_3dof(s))
    m = c.models
    w = np.array([3.0, -4.0])
    assert m.update(w)
    Qs = m.stage_weights()
    tab = m.table
    for j in (0, 13, 57, tab.n_lin - 1):
        psi, va = tab.x[j, 2], tab.u[j, 0]
        g = va * np.array([math.cos(psi), math.sin(psi)]) + w       # ground velocity
        t = g / np.linalg.norm(g)
        n = np.array([-t[1], t[0]])
        assert t @ Qs[j, :2, :2] @ t == pytest.approx(10.0)
        assert n @ Qs[j, :2, :2] @ n == pytest.approx(300.0)
        assert t @ Qs[j, :2, :2] @ n == pytest.approx(0.0, abs=1e-9)
        assert Qs[j, 2, 2] == 0.1 and Qs[j, 0, 2] == 0.0
        dt = float(c.problem.h_nominal[-1])
        own = dare_batch(m.tables[dt].A[j:j + 1], m.tables[dt].B[j:j + 1], Qs[j],
                         np.diag(c.problem.R))[0]
        np.testing.assert_allclose(m.terminal_weight(dt, j), own, rtol=1e-9)
    with pytest.raises(ScenarioError, match="Q_frame"):
        ControllerSettings(Q_frame="track")


@pytest.mark.slow
def test_light_turbulence_6dof_path_error_halves_with_the_path_frame(paper_scenario,
                                                                     paper_trajectory):
    """6-DOF plant, 4 m/s from the north-east, light turbulence, seed 0: the chapter's
    Q = diag(100, 100, 0.1) on the north and east errors flew 1.18–1.47 m rms in this
    class (the QP fought along-track errors that path following does not count and cut
    the turns to remove them); 10 along and 300 across the path flies 0.65–0.72 m."""
    sc = paper_scenario.with_(simulation=dataclasses.replace(
        paper_scenario.simulation, plant="6dof", wind=parse_wind("4@45"), gusts="light", seed=0))
    world = sc.with_(controller=dataclasses.replace(sc.controller, Q=(100.0, 100.0, 0.1),
                                                    Q_frame="world"))
    _, m = run_case(sc, paper_trajectory, "path")
    _, m_world = run_case(world, paper_trajectory, "path")
    assert m.completed and m_world.completed
    assert m.path_error_rms_m < 0.8
    assert m.path_error_rms_m < 0.7 * m_world.path_error_rms_m


@pytest.mark.slow
def test_speed_mode_probes_converge_under_8_mps(paper_scenario, paper_trajectory):
    """With the path-frame weights the ``speed`` mode's α = 1 QP, warm-started from the
    previous probe's solution (α = 1.05 or the parabola's vertex), stopped unconverged
    through the first turn under 8 m/s from the south-west: 0.155 m rms and a 1.15 m
    waypoint miss, where ``path`` flies 1.8 mm. Every probe now starts from the same
    iterate and the next step from the chosen plan's: 1.8 mm."""
    sc = paper_scenario.with_(simulation=dataclasses.replace(
        paper_scenario.simulation, wind=parse_wind("8@225")))
    _, m = run_case(sc, paper_trajectory, "speed")
    assert m.completed
    assert m.path_error_rms_m < 0.01
    assert m.max_waypoint_miss_m < 0.02
