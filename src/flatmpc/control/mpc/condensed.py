"""The MPC's QP condensed to its free variables and solved exactly by DAQP, a dual
active-set solver.

:class:`~flatmpc.control.mpc.qp.LinearMPC` describes its QP once, in the sparse form
OSQP takes (``min ½ zᵀPz + qᵀz`` s.t. ``l ≤ Az ≤ u``, ``z = (δx, δu, s)``). Its first
rows are the dynamics, equalities that give every predicted state from the inputs:
``E_x δx + E_w w = e`` with ``w = (δu, s)`` and ``E_x`` invertible (block
lower-bidiagonal with identity blocks), so ``δx = T e + S w`` with ``T = E_x⁻¹`` and
``S = −T E_w``. :class:`CondensedQP` eliminates them from that same description:

    min ½ wᵀ H w + fᵀ w,   H = Zᵀ P Z,  f = Zᵀ (P z₀ + q),   Z = [S; I],  z₀ = (T e, 0)
    s.t. l_C − C_x T e ≤ (C_x S + C_w) w ≤ u_C − C_x T e    (the other rows C of A)

Rows of ``A`` that bound one free variable alone (the input box, ``s ≥ 0``) are DAQP's
simple bounds. ``H``, ``S`` and the constraint transform depend on the model and the
weights only: they are computed when those change (a new Voronoi cell, a new terminal
weight), and a step updates ``f`` and the bounds, then solves from the previous active
set. An active-set solver is exact at its termination (to its tolerances, about 1e-9
here), where OSQP's ADMM stops at a tolerance; its iteration count is the number of
changes of the active set, which is small from step to step.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from flatmpc.errors import SolverError

__all__ = ["DAQP_EXIT", "DEFAULT_DAQP", "CondensedQP"]

#: DAQP settings used unless overridden.
DEFAULT_DAQP: dict[str, Any] = {"iter_limit": 1000, "primal_tol": 1e-9, "dual_tol": 1e-12,
                                "eq_reduction": -1}

#: DAQP's exit flags: > 0 solved; the others name the failure.
DAQP_EXIT = {1: "solved", 2: "solved (soft)", -1: "infeasible", -2: "cycling",
             -3: "unbounded", -4: "iteration limit", -5: "non-convex", -6: "overdetermined"}

_BIG = 1e30


def _dense_positions(M: sp.csc_matrix) -> np.ndarray:
    """Row-major positions in the dense ``M`` of the entries of ``M.data`` (CSC order)."""
    cols = np.repeat(np.arange(M.shape[1]), np.diff(M.indptr))
    return M.indices * M.shape[1] + cols


class CondensedQP:
    """A QP in OSQP's form whose first rows are equalities eliminating some variables,
    condensed and solved by DAQP.

    Parameters
    ----------
    P : scipy.sparse.csc_matrix (n, n)
        Upper triangle of the cost's Hessian (OSQP's convention).
    q : ndarray (n,)
    A : scipy.sparse.csc_matrix (m, n)
    l, u : ndarray (m,)
        Bounds; the rows ``eq_rows`` have ``l == u``.
    n_elim : int
        The first ``n_elim`` variables are eliminated by the rows ``eq_rows`` (square and
        invertible in them).
    eq_rows : slice
        The equality rows (``n_elim`` of them).
    settings : dict, optional
        DAQP settings (:data:`DEFAULT_DAQP` by default).
    """

    def __init__(self, P: sp.csc_matrix, q: np.ndarray, A: sp.csc_matrix, l: np.ndarray,
                 u: np.ndarray, n_elim: int, eq_rows: slice,
                 settings: dict[str, Any] | None = None) -> None:
        try:
            import daqp
        except ImportError:                                   # pragma: no cover
            raise SolverError("controller.qp_solver = 'daqp': the daqp package is not "
                              "installed (pip install daqp)") from None
        self._daqp = daqp
        self.settings = {**DEFAULT_DAQP, **(settings or {})}
        n, m = P.shape[0], A.shape[0]
        self.n, self.m, self.n_elim = n, m, int(n_elim)
        self.n_free = n - self.n_elim
        # where each stored value of P and A goes in their dense forms (row-major)
        self._P_lin = _dense_positions(P)
        self._A_lin = _dense_positions(A)
        self._Pd = np.zeros((n, n))
        self._P = np.zeros((n, n))
        self._Ad = np.zeros((m, n))
        rows = np.arange(m)
        eq = rows[eq_rows]
        if eq.size != self.n_elim:
            raise SolverError(f"condensed QP: {eq.size} equality rows for {self.n_elim} "
                              f"eliminated variables")
        self._eq = eq
        self._eq_rows = eq_rows                 # a slice: a view of the bounds, no copy
        others = np.setdiff1d(rows, eq)
        # rows that bound one free variable alone, with coefficient 1: DAQP's simple bounds
        Ar = A.tocsr()
        nnz = np.diff(Ar.indptr)
        single = np.zeros(m, bool)
        var_of = np.full(m, -1)
        for r in others:
            if nnz[r] == 1:
                j = Ar.indices[Ar.indptr[r]]
                if j >= self.n_elim and Ar.data[Ar.indptr[r]] == 1.0:
                    single[r] = True
                    var_of[r] = j - self.n_elim
        counts = np.bincount(var_of[single], minlength=self.n_free)
        if np.any(counts > 1):        # two rows on one variable: keep them as general rows
            dup = np.isin(var_of, np.flatnonzero(counts > 1))
            single &= ~dup
        self._bound_rows = np.flatnonzero(single)
        self._bound_vars = var_of[self._bound_rows]
        self._gen_rows = np.setdiff1d(others, self._bound_rows)
        ng = self._gen_rows.size
        # blocks that the structure makes zero, whose products the condensation skips: the
        # cost's state-input cross terms, the general rows' state columns
        Pc = P.tocoo()
        self._Pxw_zero = not np.any((Pc.row < self.n_elim) & (Pc.col >= self.n_elim))
        Ag = Ar[self._gen_rows].tocoo()
        self._Cx_zero = not np.any(Ag.col < self.n_elim)
        self._K0 = np.zeros((ng, self.n_elim))
        self._eye = np.eye(self.n_elim)
        # per-step buffers: simple bounds first, then the general rows (DAQP's layout)
        self._bu = np.full(self.n_free + ng, _BIG)
        self._bl = np.full(self.n_free + ng, -_BIG)
        self._ub, self._ug = self._bu[:self.n_free], self._bu[self.n_free:]
        self._lb, self._lg = self._bl[:self.n_free], self._bl[self.n_free:]
        self._f = np.empty(self.n_free)
        self._lb_rows = np.empty(self._bound_rows.size)
        self._ub_rows = np.empty(self._bound_rows.size)
        self._shift = np.zeros(ng)
        self._model: Any = None
        self._z = np.zeros(n)
        self._lam = np.zeros(self.n_free)
        self._new_matrices = False
        self.iterations = 0
        self.update(q=q, Px=P.data, Ax=A.data, l=l, u=u)

    # --- data ---------------------------------------------------------------------------
    def update(self, q: np.ndarray | None = None, Px: np.ndarray | None = None,
               Ax: np.ndarray | None = None, l: np.ndarray | None = None,
               u: np.ndarray | None = None) -> None:
        """New values of the data (matrices in their set-up structure). A new ``Px`` or
        ``Ax`` re-condenses; the vectors take effect at the next :meth:`solve`."""
        if Px is not None or Ax is not None:
            self._condense(Px, Ax)
        if q is not None:
            self._q = np.asarray(q, float)
        if l is not None:
            self._l = np.asarray(l, float)
        if u is not None:
            self._u = np.asarray(u, float)

    def _condense(self, Px: np.ndarray | None, Ax: np.ndarray | None) -> None:
        ne = self.n_elim
        if Px is not None:
            Pd = self._Pd
            Pd.flat[self._P_lin] = Px                   # the upper triangle
            P = np.add(Pd, Pd.T, out=self._P)           # in place: no new 100 x 100 arrays
            P.flat[::P.shape[0] + 1] = Pd.flat[::P.shape[0] + 1]
        if Ax is not None:
            Ad = self._Ad
            Ad.flat[self._A_lin] = Ax
            E = Ad[self._eq_rows]                       # a view: the rows are contiguous
            Ex, Ew = E[:, :ne], E[:, ne:]
            # E_x is block lower-bidiagonal with identity blocks: triangular (finite: the
            # model's matrices are checked where they are made)
            self._T = sla.solve_triangular(Ex, self._eye, lower=True, unit_diagonal=False,
                                           check_finite=False)
            S = self._T @ Ew
            np.negative(S, out=S)
            self._S = S
            C = Ad[self._gen_rows]
            self._Cx, Cw = C[:, :ne], C[:, ne:]
            if self._Cx_zero:           # the general rows bound inputs only (rate limits)
                self._Cg = np.ascontiguousarray(Cw)
                self._K = self._K0
            else:
                self._Cg = self._Cx @ self._S + Cw                 # condensed general rows
                self._K = self._Cx @ self._T                        # their shift per unit of e
        P, S, T = self._P, self._S, self._T
        Pxx, Pxw, Pww = P[:ne, :ne], P[:ne, ne:], P[ne:, ne:]
        SP = S.T @ Pxx
        H = SP @ S + Pww
        if not self._Pxw_zero:
            SPxw = S.T @ Pxw
            H += SPxw + SPxw.T
            SP += Pxw.T
        self._H = 0.5 * (H + H.T)
        self._G = SP @ T                  # f = G e + Sᵀ q_x + q_w
        self._new_matrices = True         # DAQP keeps its working set through the update

    # --- solve --------------------------------------------------------------------------
    def solve(self) -> tuple[int, np.ndarray | None, int, str]:
        """Solve with the current data: ``(exit flag, z (n,) or None, iterations, text)``;
        a flag > 0 is a solution, to DAQP's tolerances."""
        ne = self.n_elim
        e = self._l[self._eq_rows]
        q = self._q
        f = np.matmul(self._G, e, out=self._f)
        f += q[ne:]
        if np.any(q[:ne]):
            f += self._S.T @ q[:ne]
        shift = self._shift if self._Cx_zero else np.matmul(self._K, e, out=self._shift)
        np.subtract(self._l[self._gen_rows], shift, out=self._lg)
        np.subtract(self._u[self._gen_rows], shift, out=self._ug)
        np.maximum(self._lg, -_BIG, out=self._lg)
        np.minimum(self._ug, _BIG, out=self._ug)
        np.maximum(self._l[self._bound_rows], -_BIG, out=self._lb_rows)
        np.minimum(self._u[self._bound_rows], _BIG, out=self._ub_rows)
        self._lb[self._bound_vars] = self._lb_rows
        self._ub[self._bound_vars] = self._ub_rows
        bupper, blower = self._bu, self._bl
        if self._model is None:
            self._model = self._daqp.Model()
            self._model.settings = dict(self.settings)     # the set-up sees them
            self._model.setup(self._H, f, self._Cg, bupper, blower,
                              np.zeros(bupper.size, np.int32))
        elif self._new_matrices:
            # (with no general row DAQP's wrapper takes no A: it cannot index an empty one)
            self._model.update(H=self._H, f=f, A=self._Cg if self._Cg.shape[0] else None,
                               bupper=bupper, blower=blower)
        else:
            self._model.update(f=f, bupper=bupper, blower=blower)
        self._new_matrices = False
        w, _, flag, info = self._model.solve()
        self.iterations = int(info["iterations"])
        if flag <= 0 or not np.all(np.isfinite(w)):
            self.cold_start()              # the working set of a failed solve is not trusted
            return int(flag), None, self.iterations, DAQP_EXIT.get(int(flag), f"exit {flag}")
        z = np.empty(self.n)
        z[:ne] = self._T @ e + self._S @ w
        z[ne:] = w
        self._z, self._lam = z, np.asarray(info["lam"], float)
        return int(flag), z, self.iterations, DAQP_EXIT.get(int(flag), "solved")

    @property
    def solution(self) -> np.ndarray:
        """The full QP's variables ``z (n,)`` at the last solution (a view, not to be written)."""
        return self._z

    def duals(self) -> np.ndarray:
        """The multipliers ``y (m,)`` of the full QP's rows at the last solution, in OSQP's
        convention (``Pz + q + Aᵀy = 0``, ``y > 0`` where an upper bound is active).

        A row kept by the condensation keeps its multiplier (DAQP's convention is the
        same); the eliminated equalities' follow from stationarity in the eliminated
        variables, ``ν = −Tᵀ((Pz + q)_x + C_xᵀ y_C)``."""
        ne, nf = self.n_elim, self.n_free
        y = np.zeros(self.m)
        y[self._bound_rows] = self._lam[:nf][self._bound_vars]
        yc = self._lam[nf:]
        y[self._gen_rows] = yc
        g = (self._P @ self._z)[:ne] + self._q[:ne] + self._Cx.T @ yc
        y[self._eq] = -self._T.T @ g
        return y

    def cold_start(self) -> None:
        """Forget the working set (the next solve starts with no constraint active)."""
        self._model = None
