"""Trajectory value object: arc length, its inverse, heading branch, (de)serialisation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

from flatmpc.errors import TrajectoryFileError
from flatmpc.planning.trajectory import Trajectory


def test_arc_length_against_quadrature(paper_trajectory):
    tr = paper_trajectory
    for t in (5.0, 50.0, tr.tf):
        ref = quad(lambda s: float(tr.speed(s)[0]), tr.t0, t, limit=400)[0]
        np.testing.assert_allclose(tr.arc_length(t)[0], ref, rtol=1e-8)


def test_time_at_arc_inverts_arc_length(paper_trajectory):
    tr = paper_trajectory
    t = np.linspace(tr.t0, tr.tf, 1001)
    np.testing.assert_allclose(tr.time_at_arc(tr.arc_length(t)), t, atol=1e-5)


def test_heading_branch_is_query_order_independent(paper_trajectory):
    tr = paper_trajectory
    t = np.linspace(tr.t0, tr.tf, 5000)
    psi = tr.state(t)[:, 2]
    assert np.max(np.abs(np.diff(psi))) < 0.01      # continuous
    rng = np.random.default_rng(0)
    idx = rng.permutation(t.size)[:50]
    np.testing.assert_allclose(tr.state(t[idx])[:, 2], psi[idx], atol=1e-12)


def test_state_input_are_the_flat_maps(paper_trajectory):
    tr = paper_trajectory
    t = np.linspace(tr.t0, tr.tf, 300)
    x, u = tr.state_input(t)
    zd = tr.flat(t, 1)
    np.testing.assert_allclose(u[:, 0], np.hypot(zd[:, 0], zd[:, 1]))
    np.testing.assert_allclose(np.cos(x[:, 2]) * u[:, 0], zd[:, 0], atol=1e-9)


def test_round_trip_through_dict(paper_trajectory):
    tr = paper_trajectory
    tr2 = Trajectory.from_dict(tr.to_dict())
    t = np.linspace(tr.t0, tr.tf, 777)
    np.testing.assert_array_equal(tr2.flat(t), tr.flat(t))
    np.testing.assert_array_equal(tr2.state(t), tr.state(t))
    assert tr2.altitude == tr.altitude
    np.testing.assert_array_equal(tr2.waypoints, tr.waypoints)


def test_foreign_or_truncated_data_is_a_clear_error(paper_trajectory):
    d = paper_trajectory.to_dict()
    with pytest.raises(TrajectoryFileError, match="format"):
        Trajectory.from_dict({**d, "format": "something-else"})
    with pytest.raises(TrajectoryFileError, match="version"):
        Trajectory.from_dict({**d, "version": 99})
    broken = dict(d)
    del broken["knots"]
    with pytest.raises(TrajectoryFileError, match="knots"):
        Trajectory.from_dict(broken)
    with pytest.raises(TrajectoryFileError, match="malformed"):
        Trajectory.from_dict({**d, "coefficients": d["coefficients"][:3]})


def test_a_flat_output_that_stops_still_builds():
    """Regression (found by the fuzz test): a spline whose speed vanishes somewhere (an
    unverified planner iterate) must not crash the arc-length tables."""
    from scipy.interpolate import BSpline

    from flatmpc.planning.spline import clamped_knots

    knots = clamped_knots(np.array([0.0, 10.0]), 5)
    c = np.zeros((6, 2))
    c[3:, 0] = 100.0          # starts at rest, ends 100 m north
    tr = Trajectory(BSpline(knots, c, 5))
    assert np.isfinite(tr.length) and tr.length > 99.0
    assert np.all(np.diff(tr.time_at_arc(np.linspace(0, tr.length, 50))) >= 0)
