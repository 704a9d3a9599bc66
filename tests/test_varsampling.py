"""Variable-sampling models (8.24)–(8.32), the virtual-time update (8.34) and the
adaptive horizon of Remark 8.8, against finite differences and hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatmpc.errors import ScenarioError
from flatmpc.models.flat import FlatSystem
from flatmpc.models.uav3dof import UAV3DOF
from flatmpc.control.mpc.varsampling import (adaptive_horizon, alpha_linearization, bilinear_step,
                                 f_d_alpha, virtual_times)

TE = 0.05
TOL_FD = 1e-7       # central differences of a smooth map, step 1e-5
TOL_EXACT = 1e-12   # identities that hold to rounding

SYS = UAV3DOF()
WIND = np.array([0.7, -5.0])


def _points(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = np.c_[rng.uniform(-500, 500, n), rng.uniform(-500, 500, n), rng.uniform(-10, 10, n)]
    u = np.c_[rng.uniform(18, 25, n), rng.uniform(-0.43, 0.43, n)]
    return x, u


def _fd(fun, v: np.ndarray, h: float = 1e-5) -> np.ndarray:
    """Central-difference Jacobian of ``fun`` (R^m → R^n) at ``v``: (n, m)."""
    cols = []
    for i in range(v.size):
        e = np.zeros(v.size)
        e[i] = h * max(1.0, abs(v[i]))
        cols.append((fun(v + e) - fun(v - e)) / (2 * e[i]))
    return np.stack(cols, axis=1)


def test_f_d_alpha_is_stretched_euler():
    x, u = _points(20, 0)
    a = np.linspace(0.2, 1.5, 20)
    out = f_d_alpha(SYS, x, u, a, TE, WIND)
    assert out.shape == (20, 3)
    expected = x + (a * TE)[:, None] * SYS.dynamics(x, u, WIND)
    assert np.allclose(out, expected, atol=TOL_EXACT, rtol=0)
    # α = 1 is the Euler model (8.7)
    assert np.allclose(f_d_alpha(SYS, x[0], u[0], 1.0, TE), x[0] + TE * SYS.dynamics(x[0], u[0]))


@pytest.mark.parametrize("alpha_j", [1.0, 0.6])
def test_matrices_against_finite_differences(alpha_j):
    """A, B1 of (8.30)–(8.31) and the Taylor B2 are the Jacobians of (8.24) in x, u, α."""
    x, u = _points(8, 1)
    lin = alpha_linearization(SYS, x, u, TE, alpha_j, WIND)
    chap = alpha_linearization(SYS, x, u, TE, alpha_j, WIND, form="chapter")
    for j in range(x.shape[0]):
        xj, uj = x[j], u[j]
        fx = _fd(lambda v: f_d_alpha(SYS, v, uj, alpha_j, TE, WIND), xj)
        fu = _fd(lambda v: f_d_alpha(SYS, xj, v, alpha_j, TE, WIND), uj)
        fa = _fd(lambda v: f_d_alpha(SYS, xj, uj, v[0], TE, WIND), np.array([alpha_j]))[:, 0]
        for m in (lin, chap):
            assert np.allclose(m.A[j], fx, atol=TOL_FD, rtol=0)
            assert np.allclose(m.B1[j], fu, atol=TOL_FD, rtol=0)
        assert np.allclose(lin.B2[j], fa, atol=TOL_FD, rtol=0)
        # the chapter's B2 (8.32) is not ∂f_d/∂α: it differs by −Te (f_x x^j + f_u u^j)
        fxc, fuc = SYS.jacobians(xj, uj)
        assert np.allclose(chap.B2[j], fa - TE * (fxc @ xj + fuc @ uj), atol=TOL_FD, rtol=0)


@pytest.mark.parametrize("form", ["taylor", "chapter"])
def test_alpha_one_reproduces_euler_model(form):
    """α^j = α = 1: A = I + Te f_x, B = Te f_u, d = Te (f − f_x x − f_u u), as (8.13)–(8.14)."""
    x, u = _points(10, 2)
    m = alpha_linearization(SYS, x, u, TE, 1.0, WIND, form=form)
    fx, fu = SYS.jacobians_batch(x, u)
    f = SYS.dynamics(x, u, WIND)
    d = TE * (f - np.einsum("nij,nj->ni", fx, x) - np.einsum("nij,nj->ni", fu, u))
    assert np.allclose(m.A, np.eye(3) + TE * fx, atol=TOL_EXACT, rtol=0)
    assert np.allclose(m.B1, TE * fu, atol=TOL_EXACT, rtol=0)
    assert np.allclose(m.B2 * 1.0 + m.c, d, atol=1e-10, rtol=0)
    # and the model is exact (equal to (8.24)) at the linearization point
    pred = np.einsum("nij,nj->ni", m.A, x) + np.einsum("nij,nj->ni", m.B1, u) + m.B2 + m.c
    assert np.allclose(pred, f_d_alpha(SYS, x, u, 1.0, TE, WIND), atol=1e-9, rtol=0)


def test_taylor_exact_along_alpha_chapter_is_not():
    """At (x^j, u^j) the Taylor model equals (8.24) for every α; the chapter's only at α^j."""
    x, u = _points(6, 3)
    tay = alpha_linearization(SYS, x, u, TE, 1.0, WIND)
    chap = alpha_linearization(SYS, x, u, TE, 1.0, WIND, form="chapter")

    def pred(m, a):
        return (np.einsum("nij,nj->ni", m.A, x) + np.einsum("nij,nj->ni", m.B1, u)
                + m.B2 * a + m.c)

    for a in (0.3, 0.8, 1.4):
        exact = f_d_alpha(SYS, x, u, a, TE, WIND)
        assert np.allclose(pred(tay, a), exact, atol=1e-9, rtol=0)
        assert not np.allclose(pred(chap, a), exact, atol=1e-3, rtol=0)


def test_taylor_model_invariant_to_heading_relabelling():
    """Adding 2π to Ψ (state and linearization point) changes nothing in the Taylor model."""
    x, u = _points(5, 4)
    shift = np.array([0.0, 0.0, 2 * math.pi])
    a = 0.7
    for form, same in (("taylor", True), ("chapter", False)):
        m0 = alpha_linearization(SYS, x, u, TE, 1.0, form=form)
        m1 = alpha_linearization(SYS, x + shift, u, TE, 1.0, form=form)
        p0 = np.einsum("nij,nj->ni", m0.A, x) + np.einsum("nij,nj->ni", m0.B1, u) + m0.B2 * a + m0.c
        p1 = (np.einsum("nij,nj->ni", m1.A, x + shift) + np.einsum("nij,nj->ni", m1.B1, u)
              + m1.B2 * a + m1.c) - shift
        assert np.allclose(p0, p1, atol=1e-9) is same


def test_bilinear_model():
    """(8.27) read as bilinear: exact at (x^j, u^j) for all α, equal to (8.28) at α = α^j,
    and second-order accurate in (x − x^j, u − u^j)."""
    xj, uj = _points(6, 5)
    rng = np.random.default_rng(6)
    for a in (0.5, 1.0, 1.3):
        assert np.allclose(bilinear_step(SYS, xj, uj, a, xj, uj, TE, WIND),
                           f_d_alpha(SYS, xj, uj, a, TE, WIND), atol=TOL_EXACT, rtol=0)
    dx = rng.normal(0, 1, xj.shape) * [1.0, 1.0, 0.05]
    du = rng.normal(0, 1, uj.shape) * [0.5, 0.02]
    chap = alpha_linearization(SYS, xj, uj, TE, 1.0, WIND, form="chapter")
    lin = (np.einsum("nij,nj->ni", chap.A, xj + dx) + np.einsum("nij,nj->ni", chap.B1, uj + du)
           + chap.B2 * 1.0)
    assert np.allclose(bilinear_step(SYS, xj + dx, uj + du, 1.0, xj, uj, TE, WIND), lin, atol=1e-10)
    errs = []
    for s in (1.0, 0.5):
        b = bilinear_step(SYS, xj + s * dx, uj + s * du, 0.8, xj, uj, TE, WIND)
        errs.append(np.abs(b - f_d_alpha(SYS, xj + s * dx, uj + s * du, 0.8, TE, WIND)).max())
    assert errs[1] < 0.3 * errs[0]          # halving the step divides the error by ~4


class _Unicycle(FlatSystem):
    """A user system without ``jacobians_batch`` (finite-difference Jacobians)."""

    n_x, n_u, n_z, q = 3, 2, 2, 2
    state_names, input_names = ("x", "y", "psi"), ("v", "w")

    def state(self, flags):  # pragma: no cover - not needed here
        raise NotImplementedError

    def input(self, flags):  # pragma: no cover
        raise NotImplementedError

    def dynamics(self, x, u, d=None):
        x, u = np.asarray(x, float), np.asarray(u, float)
        return np.stack([u[..., 0] * np.cos(x[..., 2]), u[..., 0] * np.sin(x[..., 2]),
                         u[..., 1] * np.ones_like(x[..., 2])], axis=-1)


def test_user_system_without_batch_jacobians():
    x, u = _points(4, 7)
    m = alpha_linearization(_Unicycle(), x, u, TE, 0.9)
    for j in range(4):
        fx = _fd(lambda v: f_d_alpha(_Unicycle(), v, u[j], 0.9, TE), x[j])
        assert np.allclose(m.A[j], fx, atol=1e-6, rtol=0)


def test_linearization_input_checks():
    x, u = _points(3, 8)
    with pytest.raises(ScenarioError, match="Te"):
        alpha_linearization(SYS, x, u, 0.0)
    with pytest.raises(ScenarioError, match="form"):
        alpha_linearization(SYS, x, u, TE, form="exact")
    with pytest.raises(ScenarioError, match="u_j"):
        alpha_linearization(SYS, x, u[:2], TE)
    with pytest.raises(ScenarioError, match="x_j"):
        alpha_linearization(SYS, x[:, :2], u, TE)
    with pytest.raises(ScenarioError, match="alpha_j"):
        alpha_linearization(SYS, x, u, TE, alpha_j=-1.0)
    m = alpha_linearization(SYS, x[0], u[0], TE)          # a single point is accepted
    assert m.A.shape == (1, 3, 3) and m.B1.shape == (1, 3, 2) and m.B2.shape == (1, 3)


# --------------------------------------------------------------- (8.34) and Remark 8.8
def test_virtual_times():
    assert np.allclose(virtual_times(10.0, 0.5, 0.01, n=4), 10.0 + 0.005 * np.arange(5))
    a = np.array([1.0, 0.5, 0.25])
    assert np.allclose(virtual_times(2.0, a, 0.1), [2.0, 2.1, 2.15, 2.175])
    assert np.allclose(virtual_times(2.0, a, 0.1, n=5), [2.0, 2.1, 2.15, 2.175, 2.2, 2.225])
    assert np.allclose(virtual_times(2.0, 1.0, 0.1, n=4, tf=2.25), [2.0, 2.1, 2.2, 2.25, 2.25])
    with pytest.raises(ScenarioError, match="n"):
        virtual_times(0.0, 1.0, 0.01)


@pytest.mark.parametrize("alpha, Np, expected", [
    (1.0, 7, 7),                 # nominal: unchanged
    (0.5, 7, 14),                # half-length steps: twice as many
    (1.5, 7, 5),                 # ceil(7 / 1.5)
    (np.full(7, 0.999999), 7, 8),  # just short of the span: one more stage
    ([1.0, 1.0, 0.5, 0.5], 4, 6),  # 1 + 1 + 0.5 + 0.5 + 0.5 + 0.5 (last value extended)
])
def test_adaptive_horizon_cumulative(alpha, Np, expected):
    a = np.atleast_1d(np.asarray(alpha, float))
    n = adaptive_horizon(alpha, Np)
    ext = np.concatenate([a, np.full(50, a[-1])])
    # the defining property: the smallest n whose stretched steps cover Np nominal steps
    assert np.cumsum(ext)[n - 1] >= Np - 1e-9
    assert n == 1 or np.cumsum(ext)[n - 2] < Np - 1e-9
    assert n == expected


def test_adaptive_horizon_rules_and_bounds():
    a = [0.5, 0.5, 1.0, 1.0]            # sum over Np = 4 stages: 3.0, mean 0.75
    assert adaptive_horizon(a, 4) == 5                  # 0.5 + 0.5 + 1 + 1 + 1 = 4
    assert adaptive_horizon(a, 4, rule="mean") == 6     # ceil(4 / 0.75)
    assert adaptive_horizon(0.1, 7, n_max=20) == 20     # capped
    assert adaptive_horizon(3.0, 7, n_min=4) == 4       # floored
    assert adaptive_horizon(np.ones(3), 7, rule="mean") == 7
    for kwargs, field in (({"alpha": 0.0, "Np": 7}, "alpha"), ({"alpha": 1.0, "Np": 0}, "Np"),
                          ({"alpha": 1.0, "Np": 7, "rule": "x"}, "rule"),
                          ({"alpha": 1.0, "Np": 7, "n_max": 0}, "n_max")):
        with pytest.raises(ScenarioError, match=field):
            adaptive_horizon(**kwargs)
