"""The linearization table along a flat reference (Sect. 8.3.1): ``N_l`` affine models
selected by Voronoi cell.

:class:`LinearizationTable` picks ``N_l`` points
``l^j = (x^j, u^j)`` equidistant in arc length along a :class:`~flatmpc.planning.trajectory.Trajectory`
(8.9), Remark 8.6, and stores for each the affine model (8.13)

    x⁺ ≈ A_j x + B_j u + d_j + E_j (w − w_0),

with ``A_j, B_j`` of (8.11), ``d_j`` of (8.14), and ``E_j = ∂f^d/∂d`` the sensitivity to
the wind ``w`` about the wind ``w_0`` the table was built for. The active model is the
Voronoi cell (8.15)–(8.16) of the nearest point in a scaled feature space, found with a
``scipy.spatial.cKDTree``; :meth:`LinearizationTable.error_bounds` estimates the bound
(8.17) per cell by sampling.

Voronoi feature space
---------------------
A pair ``(x, u)`` is mapped to features in metres: every non-angle state times its
``state_scale`` (default 1, positions in m); every angle state ``ψ`` to the two features
``L cos ψ, L sin ψ`` with ``L = state_scale[i]`` (default 50 m per rad), which makes the
distance continuous across the ``±π`` wrap and independent of the unwrapping branch;
every input times ``input_scale`` (UAV default: 2 m per m/s of airspeed, 50 m per rad
of bank). At a crossing of the path with itself a heading difference ``Δψ`` separates the
two passes by ``2 L sin(Δψ/2)``: about 60 m for the paper's 74° crossing, four times the
default point spacing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from flatmpc.control.mpc.discretize import (WIND_DIM, air_relative_reference, check_dt,
                                            check_method, dare_batch, discrete_jacobians,
                                            discretize, wind_jacobian)
from flatmpc.errors import ScenarioError
from flatmpc.planning.trajectory import Trajectory

__all__ = ["CellErrorBounds", "LinearizationTable"]

#: Neighbours tried before the KD-tree in :meth:`LinearizationTable.select_one`.
_LOCAL_K = 8


@dataclass(frozen=True)
class CellErrorBounds:
    """Sampled linearization-error bound (8.17) per Voronoi cell.

    Attributes
    ----------
    max_norm : ndarray (N_l,)
        Largest ``‖β_j(x, u)‖₂`` over the samples that fell in cell j (state units mixed:
        m and rad; NaN for a cell no sample fell in).
    max_abs : ndarray (N_l, n_x)
        Largest ``|β_j|`` per state component.
    samples : ndarray (N_l,) of int
        Number of samples that fell in each cell.
    """

    max_norm: np.ndarray
    max_abs: np.ndarray
    samples: np.ndarray


class LinearizationTable:
    """``N_l`` affine models (8.13) along a reference, selected by Voronoi cell (8.16).

    Parameters
    ----------
    trajectory : Trajectory
        The reference; its ``system`` gives the model.
    n_lin : int
        Number of linearization points ``N_l`` (>= 1), equidistant in arc length, the
        first at the start and the last at the end of the reference.
    dt : float
        Discretization step of the model [s].
    method : {"euler", "rk4"}
        Discretization (8.7) or RK4.
    wind : array_like (2,), optional
        Wind ``w_0`` the points and models are built for: the points lie on the
        wind-aware reference (see module notes) and ``d_j`` includes ``w_0``. Default 0.
    state_scale, input_scale : array_like, optional
        Scaling of the Voronoi feature space (module notes). Defaults: 1 per non-angle
        state, 50 m/rad per angle state; inputs ``(2, 50)`` for a 2-input system, else 1.

    Attributes
    ----------
    times, arc : ndarray (N_l,)
        Reference time and arc length of each point.
    x : ndarray (N_l, n_x)
    u : ndarray (N_l, n_u)
    A : ndarray (N_l, n_x, n_x)
    B : ndarray (N_l, n_x, n_u)
    d : ndarray (N_l, n_x)
        Affine terms (8.14), wind ``w_0`` included.
    E : ndarray (N_l, n_x, 2)
        Wind sensitivity ``∂f^d/∂d``.
    wind : ndarray (2,)
        ``w_0``.
    """

    def __init__(self, trajectory: Trajectory, n_lin: int = 200, dt: float = 0.01,
                 method: str = "euler", wind: np.ndarray | None = None,
                 state_scale: np.ndarray | None = None,
                 input_scale: np.ndarray | None = None) -> None:
        if isinstance(n_lin, bool) or not isinstance(n_lin, (int, np.integer)) or n_lin < 1:
            raise ScenarioError(f"n_lin: expected an integer >= 1, got {n_lin!r}")
        check_method(method)
        self.dt = check_dt(dt)
        self.method = method
        self.trajectory = trajectory
        self.system = sys_ = trajectory.system
        self.n_lin = int(n_lin)
        nx, nu = sys_.n_x, sys_.n_u
        if state_scale is None:
            ss = np.ones(nx)
            ss[list(sys_.angle_states)] = 50.0
        else:
            ss = np.asarray(state_scale, float)
            if ss.shape != (nx,) or np.any(~np.isfinite(ss)) or np.any(ss < 0):
                raise ScenarioError(f"state_scale: expected {nx} finite numbers >= 0, got {state_scale!r}")
        if input_scale is None:
            us = np.array([2.0, 50.0]) if nu == 2 else np.ones(nu)
        else:
            us = np.asarray(input_scale, float)
            if us.shape != (nu,) or np.any(~np.isfinite(us)) or np.any(us < 0):
                raise ScenarioError(f"input_scale: expected {nu} finite numbers >= 0, got {input_scale!r}")
        self.state_scale = ss
        self.input_scale = us
        self._angle = np.zeros(nx, bool)
        self._angle[list(sys_.angle_states)] = True
        self._ia = np.flatnonzero(self._angle)
        self._ib = np.flatnonzero(~self._angle)
        self._sa = ss[self._ia]
        self._sb = ss[self._ib]
        self._lin_a = [(int(i), float(ss[i])) for i in self._ia]
        self._lin_b = [(int(i), float(ss[i])) for i in self._ib]
        self._lin_u = [(i, float(v)) for i, v in enumerate(us)]
        if self.n_lin == 1:
            self.arc = np.array([0.5 * trajectory.length])
        else:
            self.arc = np.linspace(0.0, trajectory.length, self.n_lin)
        self.times = np.asarray(trajectory.time_at_arc(self.arc), float)
        self._flags = trajectory.flags(self.times, sys_.q)
        self._x_nowind = trajectory.state(self.times)
        self._P_cache: dict[bytes, np.ndarray] = {}
        self._build(np.zeros(WIND_DIM) if wind is None else np.asarray(wind, float))

    # --- construction ----------------------------------------------------------------
    def _build(self, wind: np.ndarray, flags: np.ndarray | None = None) -> None:
        if wind.shape != (WIND_DIM,) or not np.all(np.isfinite(wind)):
            raise ScenarioError(f"wind: expected 2 finite components (m/s), got {wind!r}")
        sys_ = self.system
        self.wind = wind.copy()
        fl = self._flags if flags is None else flags
        self.x, self.u = air_relative_reference(sys_, fl, wind, self._x_nowind)
        dw = wind if np.any(wind != 0.0) else None
        fd, self.A, self.B = discrete_jacobians(sys_, self.x, self.u, self.dt, self.method, dw)
        self.d = fd - np.einsum("nij,nj->ni", self.A, self.x) - np.einsum("nij,nj->ni", self.B, self.u)
        self.E = wind_jacobian(sys_, self.x, self.u, self.dt, self.method, wind)
        feats = self.features(self.x, self.u)
        self.tree = cKDTree(feats)
        # for the local test of select_one: each point's K nearest points and the distance
        # to its (K+1)-th (no point outside the K is nearer to it than that)
        k = min(_LOCAL_K, feats.shape[0])
        if k < feats.shape[0]:
            dist, idx = self.tree.query(feats, k=k + 1)
            self._nbr = np.ascontiguousarray(idx[:, :k])
            self._nbr_r = dist[:, k].copy()
        else:                       # every point is a neighbour: the local test is exact
            self._nbr = np.tile(np.arange(k), (k, 1))
            self._nbr_r = np.full(k, np.inf)
        self._feats = feats
        self._P_cache.clear()

    @property
    def flags_nominal(self) -> np.ndarray:
        """Flags ``(q + 1, N_l, n_z)`` of the trajectory at :attr:`times`."""
        return self._flags

    def rebuild(self, wind: np.ndarray, flags: np.ndarray | None = None) -> None:
        """Rebuild the points and models in place for a new wind ``w_0`` (vectorised).

        Parameters
        ----------
        wind : array_like (2,)
        flags : ndarray (q + 1, N_l, n_z), optional
            Flags at :attr:`times` to use instead of the trajectory's, e.g. those of a
            re-timed reference (same path, other speed).
        """
        if flags is not None and np.shape(flags)[1:] != self._flags.shape[1:]:
            raise ScenarioError(f"flags: expected shape (q+1, {self.n_lin}, {self.system.n_z}), "
                                f"got {np.shape(flags)}")
        self._build(np.asarray(wind, float), flags)

    # --- Voronoi selection -------------------------------------------------------------
    @property
    def n_features(self) -> int:
        """Dimension of the feature space."""
        return self.system.n_x + int(self._angle.sum()) + self.system.n_u

    def features(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Scaled features ``(m, n_features)`` of pairs ``x (m, n_x)``, ``u (m, n_u)``."""
        x = np.atleast_2d(x)
        u = np.atleast_2d(u)
        na, nx = self._ia.size, self._ib.size
        out = np.empty((x.shape[0], nx + 2 * na + u.shape[1]))
        np.multiply(x[:, self._ib], self._sb, out=out[:, :nx])
        xa = x[:, self._ia]
        np.multiply(np.cos(xa), self._sa, out=out[:, nx:nx + na])
        np.multiply(np.sin(xa), self._sa, out=out[:, nx + na:nx + 2 * na])
        np.multiply(u, self.input_scale, out=out[:, nx + 2 * na:])
        return out

    def select(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Voronoi cell (8.15)–(8.16) of each pair: index of the nearest point, shape ``(m,)``."""
        return self.tree.query(self.features(x, u))[1]

    def select_stages(self, x: np.ndarray, u_prev: np.ndarray, x_ref: np.ndarray,
                      u_ref: np.ndarray, fx: np.ndarray, fu: np.ndarray) -> np.ndarray:
        """Cells of the stages of a horizon (the time-varying model): stage 0 by the
        measured state and the last applied input, stage k >= 1 by its reference point.

        ``fx (n, n_x)`` and ``fu (n, n_u)`` are the caller's preallocated feature buffers
        (``n`` stages); returns the cells, shape ``(n,)``.
        """
        n = fx.shape[0]
        fx[0] = x
        fu[0] = u_prev
        fx[1:] = x_ref[1:n]
        fu[1:] = u_ref[1:n]
        return self.select(fx, fu)

    def select_one(self, x: np.ndarray, u: np.ndarray, hint: int | None = None) -> int:
        """:meth:`select` for one pair ``x (n_x,)``, ``u (n_u,)`` (the per-step call).

        ``hint``, the cell of the previous step, allows an exact local test first: with
        ``d_j`` the distance to point ``j`` and ``r_j`` the distance from ``j`` to the
        nearest point outside its K neighbours, every outside point is at least
        ``r_j − d_j`` away (triangle inequality), so the nearest of the K is the nearest
        of all when it is within that; otherwise the KD-tree answers.
        """
        xl = x.tolist()
        ul = u.tolist()
        f = [xl[i] * s for i, s in self._lin_b]
        f += [s * math.cos(xl[i]) for i, s in self._lin_a]
        f += [s * math.sin(xl[i]) for i, s in self._lin_a]
        f += [ul[i] * s for i, s in self._lin_u]
        if hint is not None and 0 <= hint < self._nbr_r.size:
            cand = self._nbr[hint]
            diff = self._feats[cand] - f
            d2 = np.einsum("ij,ij->i", diff, diff)
            m = int(d2.argmin())
            dh = self._feats[hint] - f
            dj = math.sqrt(float(dh @ dh))
            if math.sqrt(float(d2[m])) <= self._nbr_r[hint] - dj:
                return int(cand[m])
        return int(self.tree.query(f)[1])

    # --- models ------------------------------------------------------------------------------
    def affine(self, j: np.ndarray | int, wind: np.ndarray | None = None) -> np.ndarray:
        """Affine terms ``d_j + E_j (w − w_0)`` of cells ``j`` → ``(m, n_x)`` (or ``(n_x,)``)."""
        dj = self.d[j]
        if wind is None:
            return dj.copy()
        dw = np.asarray(wind, float) - self.wind
        return dj + self.E[j] @ dw

    def branch_shift(self, j: np.ndarray, psi_ref: np.ndarray) -> np.ndarray:
        """Correction of ``d_j`` when cell ``j``'s angles are taken on another ``2πk`` branch.

        Parameters
        ----------
        j : ndarray (m,) of int
        psi_ref : ndarray (m, n_x)
            States whose angle entries give the branch wanted.

        Returns
        -------
        ndarray (m, n_x)
            Add to ``d_j``: ``(I − A_j) · 2πk`` on the angle components (zero when the
            branches agree), because ``f^d(x + 2πk e) = f^d(x) + 2πk e`` for an angle ``e``.
        """
        shift = np.zeros((len(j), self.system.n_x))
        ang = self._angle
        shift[:, ang] = 2 * np.pi * np.round((psi_ref[:, ang] - self.x[j][:, ang]) / (2 * np.pi))
        return shift - np.einsum("mij,mj->mi", self.A[j], shift)

    def terminal_costs(self, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
        """``P_j (N_l, n_x, n_x)``: discrete algebraic Riccati solutions of ``(A_j, B_j, Q, R)``.

        ``Q`` is the diagonal ``(n_x,)`` or one weight per cell ``(N_l, n_x, n_x)``; ``R``
        the diagonal ``(n_u,)``.

        The infinite-horizon LQ cost-to-go of the error dynamics frozen at each point, used
        as terminal weight ``(x_N − x_N^ref)ᵀ P_j (x_N − x_N^ref)``. All cells at once by
        :func:`dare_batch`; cached per ``(Q, R)`` until the next :meth:`rebuild`.
        """
        Qa = np.asarray(Q, float)
        Qd = np.diag(Qa) if Qa.ndim == 1 else Qa
        Rd = np.diag(np.asarray(R, float))
        key = Qd.tobytes() + Rd.tobytes()
        P = self._P_cache.get(key)
        if P is None:
            P = dare_batch(self.A, self.B, Qd, Rd)
            self._P_cache[key] = P
        return P

    # --- linearization error (8.17) ---------------------------------------------------------
    def residual(self, j: np.ndarray, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``β_j(x, u) = f^d(x, u) − (A_j x + B_j u + d_j)`` (8.12), at wind ``w_0``, ``(m, n_x)``."""
        dw = self.wind if np.any(self.wind != 0.0) else None
        fd = discretize(self.system, x, u, self.dt, self.method, dw)
        lin = (np.einsum("mij,mj->mi", self.A[j], x) + np.einsum("mij,mj->mi", self.B[j], u)
               + self.d[j] + self.branch_shift(j, x))
        return fd - lin

    def error_bounds(self, n_samples: int = 64, radius_x: np.ndarray | None = None,
                     radius_u: np.ndarray | None = None,
                     rng: np.random.Generator | None = None) -> CellErrorBounds:
        """Estimate (8.17), ``max ‖β_j‖`` over ``V_j``, by sampling.

        The Voronoi cells are unbounded away from the reference, so the maximum is taken
        over ``V_j`` intersected with a tube around the reference: ``N_l · n_samples``
        centres are drawn uniformly in arc length on the reference (wind-aware maps at
        the table's wind, nominal timing), each perturbed uniformly within
        ``± (radius_x, radius_u)``, and each sample is charged to the cell it falls in
        (KD-tree query), as (8.16) would select it.

        Parameters
        ----------
        n_samples : int
            Samples per cell on average (>= 1).
        radius_x : array_like (n_x,), optional
            Half-widths in the states; default half the point spacing for non-angle
            states and 0.1 rad for angles.
        radius_u : array_like (n_u,), optional
            Half-widths in the inputs; default 5 % of the largest magnitude of each input
            along the table.
        rng : numpy.random.Generator, optional
            Default ``np.random.default_rng(0)``.
        """
        if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or n_samples < 1:
            raise ScenarioError(f"n_samples: expected an integer >= 1, got {n_samples!r}")
        rng = np.random.default_rng(0) if rng is None else rng
        nx, nu = self.system.n_x, self.system.n_u
        traj = self.trajectory
        spacing = traj.length / max(self.n_lin - 1, 1)
        rx = (np.where(self._angle, 0.1, 0.5 * spacing) if radius_x is None
              else np.asarray(radius_x, float))
        ru = (0.05 * np.max(np.abs(self.u), axis=0) if radius_u is None
              else np.asarray(radius_u, float))
        if rx.shape != (nx,) or ru.shape != (nu,):
            raise ScenarioError(f"radius_x, radius_u: expected shapes ({nx},), ({nu},), "
                                f"got {rx.shape}, {ru.shape}")
        m = self.n_lin * int(n_samples)
        tc = traj.time_at_arc(rng.uniform(0.0, traj.length, m))
        xc, uc = air_relative_reference(self.system, traj.flags(tc, self.system.q), self.wind,
                                        traj.state(tc))
        xs = xc + rx * rng.uniform(-1.0, 1.0, (m, nx))
        us = uc + ru * rng.uniform(-1.0, 1.0, (m, nu))
        cell = self.select(xs, us)
        beta = np.abs(self.residual(cell, xs, us))
        norm = np.sqrt(np.sum(beta * beta, axis=1))
        max_norm = np.full(self.n_lin, -np.inf)
        max_abs = np.full((self.n_lin, nx), -np.inf)
        np.maximum.at(max_norm, cell, norm)
        np.maximum.at(max_abs, cell, beta)
        count = np.bincount(cell, minlength=self.n_lin)
        max_norm[count == 0] = np.nan
        max_abs[count == 0] = np.nan
        return CellErrorBounds(max_norm, max_abs, count)

    def summary(self) -> dict[str, Any]:
        """Plain description: number of points, spacing [m], step, method, wind."""
        return {"n_lin": self.n_lin,
                "spacing_m": self.trajectory.length / max(self.n_lin - 1, 1),
                "dt": self.dt, "method": self.method, "wind": self.wind.tolist()}
