"""Clamped B-spline bases: knot vectors and (derivative) design matrices.

Thin helpers around ``scipy.interpolate.BSpline`` used by the planner: the basis of a
clamped spline through given breakpoints, its derivative design matrices at arbitrary
times (dense, shape ``(n_t, n_c)``), and Gram matrices of a derivative by Gauss–Legendre
quadrature, exact for polynomials of the spline's degree.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import BSpline

__all__ = ["clamped_knots", "basis_matrix", "derivative_gram"]


def clamped_knots(breakpoints: np.ndarray, degree: int,
                  interior_per_segment: int | np.ndarray = 0) -> np.ndarray:
    """Clamped knot vector over ``breakpoints`` (strictly increasing), with
    ``interior_per_segment`` (one count, or one per segment) extra equally spaced simple
    knots inside each segment.

    Every interior knot is simple, so the spline is ``C^(degree-1)`` everywhere.
    """
    b = np.asarray(breakpoints, float)
    if b.ndim != 1 or b.size < 2 or np.any(np.diff(b) <= 0):
        raise ValueError("breakpoints must be a strictly increasing 1-D array of length >= 2")
    if degree < 1:
        raise ValueError(f"degree must be >= 1, got {degree}")
    n_int = np.broadcast_to(np.asarray(interior_per_segment, int), (b.size - 1,))
    parts = [np.linspace(a, c, n + 2)[:-1] for a, c, n in zip(b[:-1], b[1:], n_int)]
    inner = np.concatenate(parts + [b[-1:]])
    return np.concatenate([np.full(degree, b[0]), inner, np.full(degree, b[-1])])


def basis_matrix(knots: np.ndarray, degree: int, t: np.ndarray, nu: int = 0) -> np.ndarray:
    """Dense matrix ``M (n_t, n_c)`` with ``M @ c == BSpline(knots, c, degree).derivative(nu)(t)``."""
    n_c = len(knots) - degree - 1
    spl = BSpline(knots, np.eye(n_c), degree, extrapolate=False)
    if nu:
        spl = spl.derivative(nu)
    t = np.clip(np.asarray(t, float), knots[degree], knots[-degree - 1])
    out = spl(t)
    return np.nan_to_num(out)


def derivative_gram(knots: np.ndarray, degree: int, nu: int) -> np.ndarray:
    """Gram matrix ``G[i, j] = ∫ B_i^(nu)(t) B_j^(nu)(t) dt`` over the spline's domain."""
    spans = np.unique(knots[degree:-degree])
    n_g = max(1, degree - nu + 1)  # exact for degree 2(k-nu)
    gx, gw = np.polynomial.legendre.leggauss(n_g)
    a, b = spans[:-1], spans[1:]
    mid, half = 0.5 * (a + b), 0.5 * (b - a)
    pts = (mid[:, None] + half[:, None] * gx[None, :]).ravel()
    w = (half[:, None] * gw[None, :]).ravel()
    M = basis_matrix(knots, degree, pts, nu)
    return (M * w[:, None]).T @ M
