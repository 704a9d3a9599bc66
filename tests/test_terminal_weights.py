"""The Riccati terminal weights: every cell computed together at set-up and after each
rebuild (so that a step that changes cells solves no DARE), equal to each cell's own."""

from __future__ import annotations

import numpy as np

from flatmpc.control.mpc import discretize, linearization
from flatmpc.planning.planner import plan
from flatmpc.control.mpc import PathMPC
from flatmpc.formats.scenario_file import load_scenario
from tests._model import on_3dof


def test_weights_of_every_cell_match_each_cells_own_and_follow_the_wind(monkeypatch):
    sc = load_scenario("paper")
    tr = plan(sc.mission, sc.limits, sc.planner).trajectory
    c = PathMPC(tr, sc.limits, on_3dof(sc.controller))
    m, R = c.models, c.problem.R
    dt = float(c.problem.h_nominal[-1])
    tab = m.tables[dt]
    for j in (0, 37, tab.n_lin - 1):
        Q = m.stage_weights()[j]                     # the cell's weight (Q_frame = "path")
        own = discretize.dare_batch(tab.A[j:j + 1], tab.B[j:j + 1], Q, np.diag(R))[0]
        np.testing.assert_allclose(m.terminal_weight(dt, j), own, rtol=1e-9)
    before = m.terminal_weight(dt, 37).copy()
    assert m.update(np.array([0.0, -5.0]))           # a new wind: tables and weights rebuilt
    after = m.terminal_weight(dt, 37)
    assert not np.allclose(after, before, rtol=1e-6)
    own = discretize.dare_batch(tab.A[37:38], tab.B[37:38], m.stage_weights()[37], np.diag(R))[0]
    np.testing.assert_allclose(after, own, rtol=1e-9)
    # flying: no step solves a DARE except for a rebuild (cells change along the path)
    calls = []
    rebuilds = m.rebuilds
    real = discretize.dare_batch
    monkeypatch.setattr(linearization, "dare_batch", lambda *a, **k: calls.append(1) or real(*a, **k))
    x = tr.state(np.array([tr.t0]))[0]
    c.reset(tr.t0, np.array([x[0], x[1], x[2], 150.0, 25.0, 0.0]), np.array([25.0, 0.0]))
    cells = set()
    for k in range(0, 400):
        t = tr.t0 + 0.25 * k
        xs = tr.state(np.array([t]))[0]
        c.step(t, np.array([xs[0], xs[1], xs[2], 150.0, 25.0, 0.0]))
        cells.add(c.info.cell)
    assert len(cells) > 5
    assert len(calls) == m.rebuilds - rebuilds
