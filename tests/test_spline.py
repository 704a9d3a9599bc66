"""B-spline helpers against naive references; continuity of the planned spline."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.interpolate import BSpline

from hypothesis import given, settings
from hypothesis import strategies as st

from flatmpc.planning.spline import basis_matrix, clamped_knots, derivative_gram, design_matrix

#: The sparse basis equals the dense one to this, relative to the largest entry.
TOL_SPARSE = 1e-12


def test_clamped_knots_structure():
    t = clamped_knots(np.array([0.0, 1.0, 3.0]), 5, interior_per_segment=1)
    assert np.all(t[:6] == 0.0) and np.all(t[-6:] == 3.0)
    np.testing.assert_allclose(t[6:-6], [0.5, 1.0, 2.0])
    with pytest.raises(ValueError, match="strictly increasing"):
        clamped_knots(np.array([0.0, 0.0, 1.0]), 5)


def test_basis_matrix_matches_bspline_and_partition_of_unity():
    rng = np.random.default_rng(1)
    t = clamped_knots(np.array([0.0, 2.0, 5.0, 6.0]), 5, 2)
    n_c = len(t) - 6
    c = rng.normal(size=(n_c, 2))
    x = np.linspace(0, 6, 77)
    for nu in range(4):
        spl = BSpline(t, c, 5).derivative(nu) if nu else BSpline(t, c, 5)
        np.testing.assert_allclose(basis_matrix(t, 5, x, nu) @ c, spl(x), rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(basis_matrix(t, 5, x).sum(axis=1), 1.0, atol=1e-14)


def test_derivative_gram_against_quad():
    t = clamped_knots(np.array([0.0, 1.5, 4.0]), 5, 1)
    n_c = len(t) - 6
    G = derivative_gram(t, 5, 3)
    rng = np.random.default_rng(2)
    c = rng.normal(size=n_c)
    d3 = BSpline(t, c, 5).derivative(3)
    ref = sum(quad(lambda s: d3(s) ** 2, a, b)[0] for a, b in zip(np.unique(t)[:-1], np.unique(t)[1:]))
    np.testing.assert_allclose(c @ G @ c, ref, rtol=1e-10)


def test_planned_spline_is_c4_at_its_knots(paper_trajectory):
    """Degree 5 with simple knots: derivatives 0..4 are continuous at every interior knot."""
    spl = paper_trajectory.spline
    knots = np.unique(spl.t[6:-6])
    eps = 1e-7
    for nu in range(5):
        d = spl.derivative(nu) if nu else spl
        jump = np.abs(d(knots + eps) - d(knots - eps)).max()
        scale = np.abs(d(np.linspace(spl.t[0], spl.t[-1], 500))).max()
        assert jump <= 1e-4 * scale + 1e-9, (nu, jump, scale)


@settings(max_examples=60, deadline=None)
@given(degree=st.integers(3, 7), seed=st.integers(0, 2**32 - 1),
       segments=st.integers(1, 12), interior=st.integers(0, 3), nu=st.integers(0, 3))
def test_sparse_design_matrix_equals_the_dense_basis(degree, seed, segments, interior, nu):
    """Every derivative order, at random times and at both ends of the domain."""
    rng = np.random.default_rng(seed)
    knots = clamped_knots(np.cumsum(rng.uniform(0.2, 6.0, segments + 1)), degree, interior)
    t = np.concatenate([[knots[0], knots[-1]], rng.uniform(knots[0], knots[-1], 200)])
    dense = basis_matrix(knots, degree, t, nu)
    sparse = design_matrix(knots, degree, t, nu)
    assert sparse.shape == dense.shape
    assert np.abs(sparse.toarray() - dense).max() <= TOL_SPARSE * max(1.0, np.abs(dense).max())
    assert sparse.nnz <= t.size * (degree + 1)          # banded: linear in the size
    g, gs = derivative_gram(knots, degree, 3), derivative_gram(knots, degree, 3, sparse=True)
    assert np.abs(gs.toarray() - g).max() <= TOL_SPARSE * np.abs(g).max()
