"""Clamped B-spline bases: knot vectors and (derivative) design matrices.

Thin helpers around ``scipy.interpolate.BSpline`` used by the planner: the basis of a
clamped spline through given breakpoints, its derivative design matrices at arbitrary
times (``(n_t, n_c)``: dense, :func:`basis_matrix`, or sparse with ``degree + 1 - nu``
entries a row, :func:`design_matrix`, whose memory is linear in the spline's size), and
Gram matrices of a derivative by Gauss–Legendre quadrature, exact for polynomials of the
spline's degree.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.interpolate import BSpline

__all__ = ["clamped_knots", "basis_matrix", "design_matrix", "derivative_gram"]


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


def design_matrix(knots: np.ndarray, degree: int, t: np.ndarray, nu: int = 0) -> sp.csr_matrix:
    """Sparse ``M (n_t, n_c)`` with the values of :func:`basis_matrix`.

    The degree ``degree − nu`` basis (``BSpline.design_matrix``) times the derivative
    recursion ``B′_{i,k} = a_i B_{i,k−1} − a_{i+1} B_{i+1,k−1}``, ``a_i = k / (t_{i+k} −
    t_i)`` (0 on a repeated knot), once per order: memory and work linear in ``n_t``
    and ``n_c``. The spline's right end is evaluated from the left (the lower-degree
    basis of the clamped knots has no interval closed there)."""
    lo, hi = knots[degree], knots[-degree - 1]
    t = np.clip(np.asarray(t, float), lo, np.nextafter(hi, -np.inf) if nu else hi)
    M = BSpline.design_matrix(t, knots, degree - nu, extrapolate=False).tocsr()
    for k in range(degree - nu + 1, degree + 1):
        n = len(knots) - k - 1                       # functions of degree k
        den = knots[k:k + n + 1] - knots[:n + 1]
        a = np.divide(float(k), den, out=np.zeros_like(den), where=den > 0)
        i = np.arange(n)
        Dk = sp.csr_matrix((np.concatenate([a[:n], -a[1:n + 1]]),
                            (np.concatenate([i, i + 1]), np.concatenate([i, i]))), shape=(n + 1, n))
        M = M @ Dk
    return sp.csr_matrix(M)


def derivative_gram(knots: np.ndarray, degree: int, nu: int, sparse: bool = False) -> np.ndarray:
    """Gram matrix ``G[i, j] = ∫ B_i^(nu)(t) B_j^(nu)(t) dt`` over the spline's domain
    (banded; a ``scipy.sparse`` CSR matrix with ``sparse``)."""
    spans = np.unique(knots[degree:-degree])
    n_g = max(1, degree - nu + 1)  # exact for degree 2(k-nu)
    gx, gw = np.polynomial.legendre.leggauss(n_g)
    a, b = spans[:-1], spans[1:]
    mid, half = 0.5 * (a + b), 0.5 * (b - a)
    pts = (mid[:, None] + half[:, None] * gx[None, :]).ravel()
    w = (half[:, None] * gw[None, :]).ravel()
    if sparse:
        M = design_matrix(knots, degree, pts, nu)
        return sp.csr_matrix(M.T @ sp.diags(w) @ M)
    M = basis_matrix(knots, degree, pts, nu)
    return (M * w[:, None]).T @ M
