"""Linear MPC as a sparse OSQP problem, and the trajectory-tracking controller (8.18)–(8.19).

:class:`LinearMPC` is the generic QP core: a time-varying affine prediction model given per
stage, diagonal quadratic weights, an optional terminal weight, input boxes, input-rate
limits and softened state boxes. The QP structure is set up once; each call to
:meth:`LinearMPC.solve` only updates the bounds (and the matrix values when the model or
the terminal weight changed), warm-starts from the previous solution and solves.

:class:`TrackingMPC` is the chapter's tracking controller on top of it (Fig. 8.2):
reference from the flat trajectory, model from a :class:`~flatmpc.linearize.LinearizationTable`
selected by Voronoi cell, one verb :meth:`TrackingMPC.step`.

The QP
------
Decision variables are deviations from the reference, ``δx_k = x_k − x_k^ref``
(``k = 1..N``) and ``δu_k = u_k − u_k^ref`` (``k = 0..N−1``), plus slacks ``s ≥ 0`` of the
softened state boxes, so that OSQP's absolute tolerances are meaningful whatever the
magnitude of the positions. The problem solved is

    min  Σ_{k=1}^{N−1} ‖δx_k‖²_Q + ‖δx_N‖²_P + Σ_{k=0}^{N−1} ‖δu_k‖²_R
         + ‖u_0 − u_prev‖²_{S₁} + Σ_{k=1}^{N−1} ‖u_k − u_{k−1}‖²_S + ρ Σ s + ρ₂ Σ s²
    s.t. δx_{k+1} = A_k δx_k + B_k δu_k + c_k,   c_k = A_k x_k^ref + B_k u_k^ref + d_k − x_{k+1}^ref
         δx_0 = x_p − x_0^ref   (angle errors wrapped to (−π, π])
         u_min ≤ u_k ≤ u_max
         |u_0 − u_prev| ≤ Δ_first,   |u_k − u_{k−1}| ≤ Δ_stage   (k ≥ 1; per input, may be ∞)
         x_min − s_k ≤ x_k ≤ x_max + s_k   (k = 1..N, only components with a finite bound)

which is (8.18)–(8.19) with ``‖·‖_Q`` read as the quadratic form; ``P = 0`` is the
chapter's literal cost (no terminal term). With ``ρ`` above the largest multiplier of the
state constraints the L1 penalty is exact: the soft constraints hold whenever they can.
The input constraints are hard and always feasible together (``u_prev`` is first
clipped into the box), so the QP is always feasible.

Fallback
--------
At OSQP's iteration limit (``max_iter``, which bounds the step's worst-case time) its
last iterate is applied if finite (:attr:`SolverStatus.MAX_ITER`, counted in
:attr:`LinearMPC.status_counts`): ADMM's iterate after hundreds of iterations is close to
the optimum and, projected onto the bounds like every command, is a better command than
the previous plan (README, "Robust flight", has the measured difference).
When OSQP returns no usable solution (infeasible, non-finite, ...), no garbage reaches the
plant: the input of the last successful plan for the current time
(the plan shifted by the steps elapsed since, :attr:`SolverStatus.FALLBACK_SHIFT`) is
applied; once that plan is exhausted (or if there never was one), the reference input
(:attr:`SolverStatus.FALLBACK_REF`). Either is projected onto the current box and rate
limits. Failures are counted in :attr:`LinearMPC.failures`.

Default tracking controller
---------------------------
The chapter's literal problem (``paper-literal``: prediction step ``Te = 0.01 s``,
``N_p = 7``, no terminal cost, no wind) follows the paper reference within 0.13 m without
wind, but under 5 m/s from the east it ends 370 m off the path (3-DOF plant). The
default keeps the chapter's ``Te``, ``N_p``, ``Q``, ``R`` and makes the problem well posed:

* **wind-aware reference** (``wind_reference``): heading, airspeed and bank from
  ``ż − ŵ``, with ``ŵ`` *estimated* from the measurements (:class:`WindEstimator`:
  ground velocity from consecutive positions minus the air velocity ``v_a(cos Ψ, sin Ψ)``);
* **wind-feasible timing** (``timing``): the reference's path flown at ``σ = dτ/dt <= 1``
  so that its airspeed stays below the limit and changes no faster than the rate limit
  (:class:`WindTiming`; the paper reference needs up to 29.5 m/s under that wind);
* **wind terms of (8.35)** in the prediction model (``wind_model``);
* a **prediction step** of 0.5 s (a 3.5 s horizon; ``prediction_dt``), RK4, the model
  expanded about the reference (``affine = "reference"``), a **Riccati terminal cost**
  of the local linearization and an **input-rate penalty** ``S = R · (1 s)²``.

It flies the paper reference within 0.58 m of the path without wind and 0.58 m under
5 m/s from the east (path error rms 0.26 m and 0.24 m), with no rate or box violation;
``benchmarks/bench_mpc.py --study`` prints the effect of switching each choice off.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp

from .controller import Controller, SolverStatus, StepInfo
from .errors import ScenarioError, SolverError
from .limits import Limits
from .linearize import (
    WIND_DIM,
    LinearizationTable,
    _plain_uav,
    _uav_step,
    air_relative_reference,
    discretize,
)
from .scenario import ControllerSettings
from .trajectory import Trajectory
from .wind import Wind

__all__ = [
    "DEFAULT_OSQP",
    "LinearMPC",
    "MPCSolution",
    "ReferenceSampler",
    "TrackingMPC",
    "WindEstimator",
    "WindTiming",
    "controller_sampler",
    "retime_flags",
]

#: OSQP settings used unless overridden (deviation variables: absolute tolerances in m, rad).
DEFAULT_OSQP: dict[str, Any] = {
    "verbose": False,
    "eps_abs": 1e-5,
    "eps_rel": 1e-5,
    "max_iter": 400,
    "polishing": False,
    "warm_starting": True,
    "adaptive_rho": True,
    "check_termination": 10,
}

_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)
_INF = 1e30         # OSQP's infinity
_MAX_ITER = int(osqp.SolverStatus.OSQP_MAX_ITER_REACHED)
_OK = (_SOLVED, int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE), _MAX_ITER)
_TWO_PI = 2.0 * np.pi
_INV_TWO_PI = 1.0 / _TWO_PI


def _vecarg(name: str, v: Any, n: int, *, allow_inf: bool = False, default: float | None = None,
            lo: float | None = None) -> np.ndarray:
    if v is None:
        if default is None:
            raise ScenarioError(f"{name}: expected {n} numbers, got None")
        return np.full(n, float(default))
    a = np.asarray(v, float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise ScenarioError(f"{name}: expected {n} numbers, got shape {a.shape}")
    bad = np.isnan(a) if allow_inf else ~np.isfinite(a)
    if np.any(bad):
        raise ScenarioError(f"{name}: expected {'numbers' if allow_inf else 'finite numbers'}, got {a.tolist()}")
    if lo is not None and np.any(a < lo):
        raise ScenarioError(f"{name}: expected values >= {lo}, got {a.tolist()}")
    return a


def _stagearg(name: str, v: Any, rows: int, n: int, *, allow_inf: bool, default: float) -> np.ndarray:
    """``(n,)`` or ``(rows, n)`` → ``(rows, n)`` (per-stage values), validated, >= 0."""
    if v is None:
        return np.full((rows, n), float(default))
    a = np.asarray(v, float)
    if a.ndim <= 1:
        return np.tile(_vecarg(name, a, n, allow_inf=allow_inf, lo=0.0), (rows, 1))
    if a.shape != (rows, n):
        raise ScenarioError(f"{name}: expected {n} numbers or a ({rows}, {n}) array, got shape {a.shape}")
    bad = np.isnan(a) if allow_inf else ~np.isfinite(a)
    if np.any(bad) or np.any(a < 0):
        raise ScenarioError(f"{name}: expected numbers >= 0, got {a.tolist()}")
    return a.copy()


@dataclass(frozen=True)
class MPCSolution:
    """Result of one :meth:`LinearMPC.solve`.

    Attributes
    ----------
    u : ndarray (N, n_u)
        Planned inputs; ``u[0]`` is the command, projected exactly onto its box and rate
        bounds.
    x : ndarray (N + 1, n_x)
        Predicted states, ``x[0]`` the measurement (angles on the reference's branch).
    status : int
        A :class:`~flatmpc.controller.SolverStatus` code.
    solve_s : float
        Wall time of the whole call (bound updates, matrix update if any, solve) [s].
    iterations : int
        OSQP iterations (0 for a fallback without a solve).
    osqp_status : str
        OSQP's status text.
    """

    u: np.ndarray
    x: np.ndarray
    status: int
    solve_s: float
    iterations: int = 0
    osqp_status: str = ""

    @property
    def command(self) -> np.ndarray:
        """``u[0]``, the input to apply."""
        return self.u[0]


class LinearMPC:
    """Sparse OSQP linear MPC with a time-varying affine model (see the module notes).

    Parameters
    ----------
    n_x, n_u : int
        State and input dimensions.
    horizon : int
        ``N`` >= 1 prediction stages.
    Q : array_like (n_x,)
        Diagonal state weights (>= 0) of stages 1..N−1.
    R : array_like (n_u,)
        Diagonal input weights (> 0).
    u_min, u_max : array_like (n_u,)
        Input box (finite, ``u_min <= u_max``).
    P : array_like (n_x, n_x), optional
        Terminal weight on ``δx_N`` (symmetric PSD); default ``diag(Q)``. It can be
        changed per call (``solve(..., P=...)``); its structure is a dense block.
    du_first : array_like (n_u,), optional
        Largest ``|u_0 − u_prev|`` per input (``inf`` = none). Default none.
    du_stage : array_like (n_u,) or (N − 1, n_u), optional
        Largest ``|u_k − u_{k−1}|``, ``k >= 1``, per input (``inf`` = none), the same for
        every stage or per stage (row ``k − 1``). Default none.
    du_weight : array_like (n_u,) or (N − 1, n_u), optional
        Weights ``S`` of ``Σ_{k≥1} ‖u_k − u_{k−1}‖²_{S_k}`` (default 0), uniform or per stage.
    du_weight_first : array_like (n_u,), optional
        Weights ``S₁`` of ``‖u_0 − u_prev‖²_{S₁}`` (default 0).
    rate_penalty : {"deviation", "absolute"}
        What the rate weights penalise. ``"absolute"``: the input's own moves, as
        written above (which also penalises following a varying ``u_ref``, so the plan
        lags it). ``"deviation"`` (default): the moves' departure from the reference's,
        ``(u_k − u_{k−1}) − (u_k^ref − u_{k−1}^ref)`` between stages and
        ``(u_0 − u_prev) − (u_1^ref − u_0^ref) / steps_per_stage[0]`` for the first move
        (the reference's mean rate over stage 0, times ``Te``), so that following the
        reference costs nothing.
    x_min, x_max : array_like (n_x,), optional
        Soft state box (``±inf`` where none); default none.
    slack_weight : float, optional
        L1 penalty ``ρ`` per unit of state-box violation (cost units); default
        ``1e3 · max(Q, R)``.
    slack_quad : float
        Quadratic penalty ``ρ₂`` on the slacks, relative to ``max(Q, R)`` (keeps the QP
        strictly convex).
    angle_states : sequence of int
        States that are angles: their errors are wrapped to (−π, π] (the measurement is
        moved by ``2πk`` to the branch of ``x_ref[0]``; the model must be given on that
        branch). Do not put box constraints on them.
    steps_per_stage : float or array_like (N,)
        Calls to :meth:`solve` per prediction stage (``dt_pred / Te``), uniform or per
        stage; used by the fallback to shift the last plan in time.
    osqp_settings : dict, optional
        Overrides of :data:`DEFAULT_OSQP`.

    Notes
    -----
    To add an input with its own bounds and cost but no rate limit (e.g. a path-following
    speed factor α), build with ``n_u + 1`` inputs, ``du_first``/``du_stage`` ``inf`` for
    it, and pass its column in ``B`` and its reference value in ``u_ref``.
    """

    def __init__(self, n_x: int, n_u: int, horizon: int, Q: Any, R: Any, u_min: Any, u_max: Any,
                 *, P: Any = None, du_first: Any = None, du_stage: Any = None,
                 du_weight: Any = None, du_weight_first: Any = None,
                 x_min: Any = None, x_max: Any = None, slack_weight: float | None = None,
                 slack_quad: float = 1.0, angle_states: tuple[int, ...] = (),
                 steps_per_stage: Any = 1.0, rate_penalty: str = "deviation",
                 osqp_settings: dict[str, Any] | None = None) -> None:
        for name, v, lo in (("n_x", n_x, 1), ("n_u", n_u, 1), ("horizon", horizon, 1)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise ScenarioError(f"{name}: expected an integer >= {lo}, got {v!r}")
        nx, nu, N = int(n_x), int(n_u), int(horizon)
        self.n_x, self.n_u, self.N = nx, nu, N
        self.Q = _vecarg("Q", Q, nx, lo=0.0)
        self.R = _vecarg("R", R, nu)
        if np.any(self.R <= 0):
            raise ScenarioError(f"R: expected weights > 0 (positive definite), got {self.R.tolist()}")
        self.u_min = _vecarg("u_min", u_min, nu)
        self.u_max = _vecarg("u_max", u_max, nu)
        if np.any(self.u_min > self.u_max):
            raise ScenarioError(f"u_min, u_max: expected u_min <= u_max, got {self.u_min.tolist()}, "
                                f"{self.u_max.tolist()}")
        self.du_first = _vecarg("du_first", du_first, nu, allow_inf=True, default=np.inf, lo=0.0)
        self.du_stage = _stagearg("du_stage", du_stage, max(N - 1, 0), nu, allow_inf=True, default=np.inf)
        self.du_weight = _stagearg("du_weight", du_weight, max(N - 1, 0), nu, allow_inf=False, default=0.0)
        self.du_weight_first = _vecarg("du_weight_first", du_weight_first, nu, default=0.0, lo=0.0)
        self.x_min = _vecarg("x_min", x_min, nx, allow_inf=True, default=-np.inf)
        self.x_max = _vecarg("x_max", x_max, nx, allow_inf=True, default=np.inf)
        if np.any(self.x_min > self.x_max):
            raise ScenarioError("x_min, x_max: expected x_min <= x_max")
        wmax = max(float(self.Q.max()), float(self.R.max()))
        slack_weight = 1e3 * wmax if slack_weight is None else slack_weight
        sps = np.broadcast_to(np.asarray(steps_per_stage, float), (N,)).copy() \
            if np.ndim(steps_per_stage) <= 1 and np.size(steps_per_stage) in (1, N) else None
        if sps is None or np.any(~np.isfinite(sps)) or np.any(sps <= 0):
            raise ScenarioError(f"steps_per_stage: expected a number > 0 or {N} of them, got {steps_per_stage!r}")
        for name, v in (("slack_weight", slack_weight), ("slack_quad", slack_quad)):
            if not np.isfinite(v) or v <= 0:
                raise ScenarioError(f"{name}: expected a finite number > 0, got {v!r}")
        if rate_penalty not in ("deviation", "absolute"):
            raise ScenarioError(f"rate_penalty: expected 'deviation' or 'absolute', got {rate_penalty!r}")
        self.rate_penalty = rate_penalty
        self.angle_states = tuple(int(i) for i in angle_states)
        if any(i < 0 or i >= nx for i in self.angle_states):
            raise ScenarioError(f"angle_states: expected indices in [0, {nx}), got {angle_states!r}")
        self.steps_per_stage = sps
        self._stage_ends = np.cumsum(sps)       # solves elapsed at the end of each stage
        self._ang = np.array(self.angle_states, int)
        self._rate_idx = np.flatnonzero(np.any(np.isfinite(self.du_stage), axis=0))
        self._soft_idx = np.flatnonzero(np.isfinite(self.x_min) | np.isfinite(self.x_max))
        P0 = np.diag(self.Q) if P is None else self._check_P(P)
        self._scale = 1.0 / max(float(self.Q.max()), float(self.R.max()))
        self._slack_w = float(slack_weight)
        self._slack_q = float(slack_quad) * wmax
        settings = dict(DEFAULT_OSQP)
        settings.update(osqp_settings or {})
        self._settings = settings
        self._build(P0)
        self.failures = 0
        self.status_counts: dict[int, int] = {}
        self.reset()

    # --- structure ---------------------------------------------------------------------------
    def _check_P(self, P: Any) -> np.ndarray:
        Pm = np.asarray(P, float)
        if Pm.shape != (self.n_x, self.n_x) or not np.all(np.isfinite(Pm)):
            raise ScenarioError(f"P: expected a finite ({self.n_x}, {self.n_x}) matrix, got shape {Pm.shape}")
        if not np.allclose(Pm, Pm.T, rtol=1e-9, atol=1e-12 * max(1.0, float(np.abs(Pm).max()))):
            raise ScenarioError("P: expected a symmetric matrix")
        return 0.5 * (Pm + Pm.T)

    def _build(self, P0: np.ndarray) -> None:
        nx, nu, N = self.n_x, self.n_u, self.N
        nr, ns = self._rate_idx.size, self._soft_idx.size
        ox, ou, os_ = 0, N * nx, N * nx + N * nu          # variable offsets
        nvar = os_ + N * ns
        self.n_var = nvar
        # ---- cost (upper triangle) ----------------------------------------------------
        pr: list[np.ndarray] = []
        pc: list[np.ndarray] = []
        pv: list[np.ndarray] = []
        idx = np.arange(N - 1)
        for i in range(nx):      # stages 1..N−1, diagonal Q
            col = ox + idx * nx + i
            pr.append(col)
            pc.append(col)
            pv.append(np.full(N - 1, 2.0 * self.Q[i]))
        iu, ju = np.triu_indices(nx)
        base = ox + (N - 1) * nx
        self._p_term_rows, self._p_term_cols = base + iu, base + ju
        pr.append(base + iu)
        pc.append(base + ju)
        pv.append(np.full(iu.size, np.nan))      # placeholder, set below
        for i in range(nu):
            col = ou + np.arange(N) * nu + i
            pr.append(col)
            pc.append(col)
            pv.append(np.full(N, 2.0 * self.R[i]))
        if ns:
            col = os_ + np.arange(N * ns)
            pr.append(col)
            pc.append(col)
            pv.append(np.full(N * ns, 2.0 * self._slack_q))
        # input-rate penalty: S1 (u_0 − u_prev)² + Σ_{k≥1} S (u_k − u_{k−1})²
        S, S1 = self.du_weight, self.du_weight_first
        for i in range(nu):
            col = ou + np.arange(N) * nu + i
            diag = np.zeros(N)
            diag[0] += S1[i]
            if N > 1:
                diag[1:] += S[:, i]
                diag[:-1] += S[:, i]
            if np.any(diag):
                pr.append(col)
                pc.append(col)
                pv.append(2.0 * diag)
            if N > 1 and np.any(S[:, i] > 0):
                pr.append(col[:-1])
                pc.append(col[1:])
                pv.append(-2.0 * S[:, i])
        rows = np.concatenate(pr)
        cols = np.concatenate(pc)
        vals = np.concatenate(pv)
        vals[np.isnan(vals)] = 0.0
        Pcsc = sp.coo_matrix((vals, (rows, cols)), shape=(nvar, nvar)).tocsc()   # sums duplicates
        Pcsc.sort_indices()
        tr_, tc_ = base + iu, base + ju
        self._p_term_pos = np.array([Pcsc.indptr[c] + np.searchsorted(
            Pcsc.indices[Pcsc.indptr[c]:Pcsc.indptr[c + 1]], r) for r, c in zip(tr_, tc_)], int)
        self._p_term_iu, self._p_term_ju = iu, ju
        self._Px = np.array(Pcsc.data, float)
        self._Px[self._p_term_pos] = 2.0 * P0[iu, ju]
        self._Px *= self._scale
        self._P_term = P0.copy()
        Pcsc.data = self._Px.copy()
        q = np.zeros(nvar)
        if ns:
            q[os_:] = self._slack_w * self._scale
        self._q = q
        self._q_u = q[ou:ou + N * nu].reshape(N, nu)      # view: rate-penalty linear terms
        self._has_rate_cost = bool(np.any(S > 0) or np.any(S1 > 0))
        self._has_stage_rate_cost = bool(np.any(S > 0))
        # ---- constraints --------------------------------------------------------------
        ar: list[np.ndarray] = []
        ac: list[np.ndarray] = []
        av: list[np.ndarray] = []
        r = 0
        # dynamics rows r .. r+N·nx: +I on δx_{k+1}, −A_k on δx_k (k ≥ 1), −B_k on δu_k
        k = np.arange(N)
        ii = np.arange(nx)
        ar.append((r + k[:, None] * nx + ii[None, :]).ravel())
        ac.append((ox + k[:, None] * nx + ii[None, :]).ravel())
        av.append(np.ones(N * nx))
        n_fixed = N * nx
        kk, i_, j_ = np.meshgrid(np.arange(1, N), np.arange(nx), np.arange(nx), indexing="ij")
        rows_A = (r + kk * nx + i_).ravel()
        cols_A = (ox + (kk - 1) * nx + j_).ravel()
        kb, ib, jb = np.meshgrid(np.arange(N), np.arange(nx), np.arange(nu), indexing="ij")
        rows_B = (r + kb * nx + ib).ravel()
        cols_B = (ou + kb * nu + jb).ravel()
        ar += [rows_A, rows_B]
        ac += [cols_A, cols_B]
        av += [np.zeros(rows_A.size), np.zeros(rows_B.size)]
        self._r_dyn = slice(r, r + N * nx)
        r += N * nx
        # input box rows
        ar.append(r + np.arange(N * nu))
        ac.append(ou + np.arange(N * nu))
        av.append(np.ones(N * nu))
        self._r_box = slice(r, r + N * nu)
        r += N * nu
        # rate rows (k = 1..N−1, inputs with finite du_stage): δu_k − δu_{k−1}
        if nr and N > 1:
            kr, jr = np.meshgrid(np.arange(1, N), self._rate_idx, indexing="ij")
            rr = r + ((kr - 1) * nr + np.arange(nr)[None, :]).ravel()
            ar += [rr, rr]
            ac += [(ou + kr * nu + jr).ravel(), (ou + (kr - 1) * nu + jr).ravel()]
            av += [np.ones(rr.size), -np.ones(rr.size)]
            self._r_rate = slice(r, r + (N - 1) * nr)
            r += (N - 1) * nr
        else:
            self._r_rate = slice(r, r)
        # soft state rows: δx − s ≤ ·, δx + s ≥ ·, s ≥ 0
        if ns:
            ks, js = np.meshgrid(np.arange(N), np.arange(ns), indexing="ij")
            xs_col = (ox + ks * nx + self._soft_idx[js]).ravel()
            s_col = (os_ + ks * ns + js).ravel()
            m = N * ns
            for sign in (-1.0, 1.0):
                rr = r + np.arange(m)
                ar += [rr, rr]
                ac += [xs_col, s_col]
                av += [np.ones(m), np.full(m, sign)]
                r += m
            ar.append(r + np.arange(m))
            ac.append(s_col)
            av.append(np.ones(m))
            self._r_up = slice(r - 2 * m, r - m)
            self._r_lo = slice(r - m, r)
            self._r_pos = slice(r, r + m)
            r += m
        self.n_con = r
        rows = np.concatenate(ar)
        cols = np.concatenate(ac)
        labels = np.arange(1, rows.size + 1, dtype=float)
        Acsc = sp.coo_matrix((labels, (rows, cols)), shape=(r, nvar)).tocsc()
        Acsc.sort_indices()
        perm = np.empty(rows.size, int)
        perm[Acsc.data.astype(int) - 1] = np.arange(rows.size)
        self._Ax = np.empty(rows.size)
        self._Ax[perm] = np.concatenate(av)
        self._posA = perm[n_fixed:n_fixed + rows_A.size].reshape(max(N - 1, 0), nx, nx)
        self._posB = perm[n_fixed + rows_A.size:n_fixed + rows_A.size + rows_B.size].reshape(N, nx, nu)
        Acsc.data = self._Ax.copy()
        self._l = np.zeros(r)
        self._u = np.zeros(r)
        if ns:
            self._l[self._r_up] = -_INF
            self._u[self._r_lo] = _INF
            self._l[self._r_pos] = 0.0
            self._u[self._r_pos] = _INF
        self._solver = osqp.OSQP()
        try:
            self._solver.setup(Pcsc, q, Acsc, np.maximum(self._l, -1e30), np.minimum(self._u, 1e30),
                               **self._settings)
        except (ValueError, TypeError, osqp.OSQPException) as e:
            raise SolverError(f"OSQP setup failed: {e}") from None
        # per-step work buffers (no allocation of matrices in the hot path)
        self._A = np.full((N, nx, nx), np.nan)
        self._B = np.full((N, nx, nu), np.nan)
        self._AB = np.zeros((N, nx, nx + nu))
        self._xu = np.empty((N, nx + nu))
        self._n_xu = N * (nx + nu)
        self._l_dyn = self._l[self._r_dyn].reshape(N, nx)
        self._u_dyn = self._u[self._r_dyn].reshape(N, nx)
        self._lb = self._l[self._r_box].reshape(N, nu)
        self._ub = self._u[self._r_box].reshape(N, nu)
        nrr = self._rate_idx.size
        self._rate_all = bool(N > 1 and nrr == nu)
        self._l_rate = self._l[self._r_rate].reshape(max(N - 1, 0), nrr)
        self._u_rate = self._u[self._r_rate].reshape(max(N - 1, 0), nrr)
        self._neg_ds = np.maximum(-self.du_stage[:, self._rate_idx], -_INF)
        self._pos_ds = np.minimum(self.du_stage[:, self._rate_idx], _INF)
        self._xmin_c = np.maximum(self.x_min[self._soft_idx], -_INF)
        self._xmax_c = np.minimum(self.x_max[self._soft_idx], _INF)
        self._s1 = 2.0 * self._scale * self.du_weight_first
        self._s = 2.0 * self._scale * self.du_weight
        self._cres = np.zeros((N, nx))
        self._tmp = np.empty((N, nx, 1))
        self._negA = np.empty((max(N - 1, 0), nx, nx))
        self._negB = np.empty((N, nx, nu))

    # --- state -------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the previous plan and warm start (start of a run)."""
        self._plan: np.ndarray | None = None
        self._since = 0
        self._solver.warm_start(x=np.zeros(self.n_var), y=np.zeros(self.n_con))

    # --- the step ----------------------------------------------------------------------------
    def stage0_bounds(self, u_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the command ``u_0``: the box intersected with ``u_prev ± du_first``."""
        up = np.minimum(np.maximum(u_prev, self.u_min), self.u_max)
        return (np.maximum(self.u_min, up - self.du_first), np.minimum(self.u_max, up + self.du_first))

    def solve(self, x0: np.ndarray, u_prev: np.ndarray, A: np.ndarray, B: np.ndarray,
              d: np.ndarray | None, x_ref: np.ndarray, u_ref: np.ndarray,
              P: np.ndarray | None = None, model_changed: bool | None = None,
              c: np.ndarray | None = None) -> MPCSolution:
        """Solve the QP for one control step.

        Parameters
        ----------
        x0 : ndarray (n_x,)
            Measured state.
        u_prev : ndarray (n_u,)
            Previously applied input (reference of the rate limit on ``u_0``).
        A : ndarray (N, n_x, n_x)
        B : ndarray (N, n_x, n_u)
        d : ndarray (N, n_x) or None
            Stage models ``x_{k+1} = A_k x_k + B_k u_k + d_k``.
        x_ref : ndarray (N + 1, n_x)
            State reference, ``x_ref[0]`` at the current time.
        u_ref : ndarray (N, n_u)
            Input reference.
        P : ndarray (n_x, n_x), optional
            New terminal weight (matrix values updated only if it differs).
        model_changed : bool, optional
            Whether ``A`` or ``B`` differ from the previous call; ``None`` compares them.
        c : ndarray (N, n_x), optional
            The model's one-step residual along the reference,
            ``c_k = A_k x_k^ref + B_k u_k^ref + d_k − x_{k+1}^ref``, when the caller has it
            directly (then ``d`` is not used).

        Returns
        -------
        MPCSolution
        """
        t_start = time.perf_counter()
        N, nx, nu = self.N, self.n_x, self.n_u
        # --- matrices (only when something changed) ---------------------------------------
        if model_changed is None:
            model_changed = not (np.array_equal(A, self._A) and np.array_equal(B, self._B))
        upd: dict[str, np.ndarray] = {}
        if model_changed:
            self._A[...] = A
            self._B[...] = B
            self._AB[:, :, :nx] = A
            self._AB[:, :, nx:] = B
            if N > 1:
                np.negative(A[1:], out=self._negA)
                self._Ax[self._posA] = self._negA
            np.negative(B, out=self._negB)
            self._Ax[self._posB] = self._negB
            upd["Ax"] = self._Ax
        if P is not None and not np.array_equal(P, self._P_term):
            self._P_term = self._check_P(P)
            self._Px[self._p_term_pos] = (2.0 * self._scale) * self._P_term[self._p_term_iu, self._p_term_ju]
            upd["Px"] = self._Px
        # --- vectors (written in place into l, u, q) -----------------------------------------
        dx0 = x0 - x_ref[0]
        for i in self.angle_states:
            e = dx0[i]
            if not -np.pi < e <= np.pi:
                dx0[i] = np.pi - (np.pi - e) % _TWO_PI
        cd = self._l_dyn                                   # (N, n_x) view of l
        if c is None:
            xu = self._xu
            xu[:, :nx] = x_ref[:-1]
            xu[:, nx:] = u_ref
            np.matmul(self._AB, xu[:, :, None], out=self._tmp)
            np.add(self._tmp[:, :, 0], d, out=cd)
            cd -= x_ref[1:]
        else:
            cd[...] = c
        self._cres[...] = cd
        cd[0] += self._A[0] @ dx0
        self._u_dyn[...] = cd
        lb, ub = self._lb, self._ub
        np.subtract(self.u_min, u_ref, out=lb)
        np.subtract(self.u_max, u_ref, out=ub)
        up = np.minimum(np.maximum(u_prev, self.u_min), self.u_max)
        lo0 = np.maximum(self.u_min, up - self.du_first)
        hi0 = np.minimum(self.u_max, up + self.du_first)
        np.subtract(lo0, u_ref[0], out=lb[0])
        np.subtract(hi0, u_ref[0], out=ub[0])
        if N > 1 and (self._rate_all or self._has_rate_cost or self._rate_idx.size):
            dur = u_ref[1:] - u_ref[:-1]
            if self._rate_all:
                np.subtract(self._neg_ds, dur, out=self._l_rate)
                np.subtract(self._pos_ds, dur, out=self._u_rate)
            elif self._rate_idx.size:
                dr = dur[:, self._rate_idx]
                self._l_rate[...] = self._neg_ds - dr
                self._u_rate[...] = self._pos_ds - dr
        if self._soft_idx.size:
            xr = x_ref[1:, self._soft_idx]
            self._u[self._r_up] = (self._xmax_c - xr).ravel()
            self._l[self._r_lo] = (self._xmin_c - xr).ravel()
        if self._has_rate_cost:
            qu = self._q_u
            if self.rate_penalty == "absolute":
                np.multiply(self._s1, u_ref[0] - up, out=qu[0])
                if N > 1:
                    qu[1:] = 0.0
                    g = self._s * dur
                    qu[1:] += g
                    qu[:-1] -= g
            else:       # only the first move has a linear term: its offset from the reference's
                first = u_ref[0] - up
                if N > 1:
                    first -= dur[0] / self.steps_per_stage[0]
                np.multiply(self._s1, first, out=qu[0])
                qu[1:] = 0.0
            upd["q"] = self._q
        self._osqp_update(upd.get("q"), upd.get("Px"), upd.get("Ax"))
        st, sol, iters, stxt = self._osqp_solve()
        if st in _OK and sol is not None and np.isfinite(sol[: self._n_xu]).all():
            xs = np.empty((N + 1, nx))
            xs[0] = x_ref[0] + dx0
            np.add(x_ref[1:], sol[: N * nx].reshape(N, nx), out=xs[1:])
            us = u_ref + sol[N * nx: self._n_xu].reshape(N, nu)
            np.minimum(np.maximum(us[0], lo0, out=us[0]), hi0, out=us[0])
            status = (SolverStatus.OK if st == _SOLVED else
                      SolverStatus.MAX_ITER if st == _MAX_ITER else SolverStatus.INACCURATE)
            self._plan = us
            self._since = 0
            out = MPCSolution(us, xs, status, time.perf_counter() - t_start, iters, stxt)
        else:
            out = self._fallback(dx0, x_ref, lo0, hi0, u_ref, t_start, iters, stxt)
        self.status_counts[out.status] = self.status_counts.get(out.status, 0) + 1
        return out

    def _osqp_update(self, q: np.ndarray | None, Px: np.ndarray | None, Ax: np.ndarray | None) -> None:
        """Push ``l, u`` (always), ``q``, ``Px``, ``Ax`` (when given) to OSQP.

        ``l, u`` hold no infinities (they are capped at ±1e30, OSQP's infinity, at set-up),
        so the extension's update is called directly when available.
        """
        core = getattr(self._solver, "_solver", None)
        if core is not None and hasattr(core, "update_data_vec"):
            core.update_data_vec(q=q, l=self._l, u=self._u)
            if Px is not None or Ax is not None:
                core.update_data_mat(P_x=Px, P_i=None, A_x=Ax, A_i=None)
            return
        kw: dict[str, np.ndarray] = {"l": self._l, "u": self._u}
        for k, v in (("q", q), ("Px", Px), ("Ax", Ax)):
            if v is not None:
                kw[k] = v
        self._solver.update(**kw)

    def _osqp_solve(self) -> tuple[int, np.ndarray | None, int, str]:
        """Run OSQP once: ``(status_val, x, iterations, status text)``.

        Calls the extension object directly when available (the Python wrapper's result
        namespace costs about as much as the solve itself on these small problems).
        """
        core = getattr(self._solver, "_solver", None)
        if core is not None and hasattr(core, "solution"):
            core.solve()
            info = core.info
            return int(info.status_val), core.solution.x, int(info.iter), ""
        res = self._solver.solve(raise_error=False)
        return int(res.info.status_val), res.x, int(res.info.iter), str(res.info.status)

    def _fallback(self, dx0: np.ndarray, x_ref: np.ndarray, lo0: np.ndarray, hi0: np.ndarray,
                  u_ref: np.ndarray, t_start: float, iters: int, stxt: str) -> MPCSolution:
        N = self.N
        self.failures += 1
        self._since += 1
        i = int(np.searchsorted(self._stage_ends, self._since + 1e-9, side="right"))
        if self._plan is not None and i < N:
            us = np.concatenate([self._plan[i:], np.repeat(self._plan[-1:], i, axis=0)])
            status = SolverStatus.FALLBACK_SHIFT
        else:
            us = np.array(u_ref, float, copy=True)
            status = SolverStatus.FALLBACK_REF
        us = np.clip(us, self.u_min, self.u_max)
        us[0] = np.clip(us[0], lo0, hi0)
        dxs = np.empty((N + 1, self.n_x))
        dxs[0] = dx0
        du = us - u_ref
        for k in range(N):      # rare path: predicted states of the fallback inputs
            dxs[k + 1] = self._A[k] @ dxs[k] + self._B[k] @ du[k] + self._cres[k]
        xs = x_ref + dxs
        # the warm start of a failed solve is not trusted
        self._solver.warm_start(x=np.zeros(self.n_var), y=np.zeros(self.n_con))
        return MPCSolution(us, xs, status, time.perf_counter() - t_start, iters, stxt or "failed")


# --------------------------------------------------------------------------- reference
class ReferenceSampler:
    """Flat flags of a trajectory tabulated on a uniform grid, for fast reference look-ups.

    The flags ``z, ż, z̈`` are tabulated once at spacing ``h`` over ``[t0, tf + extra]``;
    past ``tf`` the reference continues in a straight line at the final velocity (so a
    horizon that runs over the end still sees a flyable reference), before ``t0`` it is
    held at the start. :meth:`reference` interpolates the flags linearly (error
    ``≈ h² |z⁽³⁾| / 8``) and applies the wind-aware flat maps
    (:func:`~flatmpc.linearize.air_relative_reference`).

    Parameters
    ----------
    trajectory : Trajectory
    h : float
        Grid spacing [s], > 0.
    extra : float
        Time tabulated past the end [s], >= 0.
    """

    def __init__(self, trajectory: Trajectory, h: float, extra: float = 0.0) -> None:
        if not np.isfinite(h) or h <= 0:
            raise ScenarioError(f"h: expected a finite grid spacing > 0 s, got {h!r}")
        if not np.isfinite(extra) or extra < 0:
            raise ScenarioError(f"extra: expected a finite time >= 0 s, got {extra!r}")
        self.trajectory = trajectory
        self.system = trajectory.system
        self.h = float(h)
        self.t0 = trajectory.t0
        n = int(np.ceil((trajectory.tf + extra - self.t0) / self.h)) + 2
        tg = self.t0 + self.h * np.arange(n)
        q = self.system.q
        inside = np.minimum(tg, trajectory.tf)
        fl = trajectory.flags(inside, q)
        past = tg > trajectory.tf
        if np.any(past):
            dt = (tg[past] - trajectory.tf)[:, None]
            fl[0, past] = fl[0, past] + dt * fl[1, past]
            fl[2:, past] = 0.0
        self._flags = fl
        q1, nz = fl.shape[0], fl.shape[2]
        self._F = np.ascontiguousarray(np.transpose(fl, (1, 0, 2)).reshape(n, q1 * nz))
        self._shape = (q1, nz)
        xs = trajectory.state(inside)
        self._branch = xs
        self.n = n
        self._fast = _plain_uav(self.system) and fl.shape[0] == 3
        self._psi = np.ascontiguousarray(xs[:, 2])
        self._inv_h = 1.0 / self.h
        self._g = float(getattr(self.system, "g", 9.81))

    def flags(self, t: np.ndarray) -> np.ndarray:
        """Interpolated flags ``(q + 1, m, n_z)`` at times ``t (m,)``."""
        s = np.maximum((np.asarray(t, float) - self.t0) / self.h, 0.0)
        i = np.minimum(s.astype(np.intp), self.n - 2)
        w = np.minimum(s - i, 1.0)[:, None]
        F = self._F
        a = F[i]
        a += (F[i + 1] - a) * w
        return a.reshape(-1, *self._shape).transpose(1, 0, 2)

    def reference(self, t: np.ndarray, wind: np.ndarray | None = None,
                  rate: np.ndarray | None = None,
                  rate_slope: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(x_ref (m, n_x), u_ref (m, n_u))`` at virtual times ``t (m,)`` under ``wind``.

        Parameters
        ----------
        t : ndarray (m,)
            Virtual times ``τ`` of the reference.
        wind : ndarray (2,), optional
            Steady wind for the wind-aware maps.
        rate, rate_slope : ndarray (m,), optional
            For a re-timed reference ``z(τ(t))``: ``σ = dτ/dt`` and ``dσ/dτ`` at each
            ``τ``; the flags become ``ż σ`` and ``z̈ σ² + ż σ dσ/dτ`` (needs ``q <= 2``).
        """
        t = np.asarray(t, float)
        if self._fast:
            return self._uav_reference(t, wind, rate, rate_slope)
        i = np.minimum(np.maximum(((t - self.t0) / self.h + 0.5).astype(int), 0), self.n - 1)
        fl = self.flags(t)
        if rate is not None:
            fl = retime_flags(fl, rate, rate_slope)
        return air_relative_reference(self.system, fl, wind, self._branch[i])

    def _uav_reference(self, t: np.ndarray, wind: np.ndarray | None, rate: np.ndarray | None,
                       rate_slope: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`reference` for the built-in UAV in closed form (same result, fewer calls)."""
        s = (t - self.t0) * self._inv_h
        np.maximum(s, 0.0, out=s)
        i = np.minimum(s.astype(np.intp), self.n - 2)
        w = np.minimum(s - i, 1.0)[:, None]
        F = self._F
        a = F[i]
        a += (F[i + 1] - a) * w                      # columns: z, ż, z̈ (2 each)
        vx, vy = a[:, 2], a[:, 3]
        ax, ay = a[:, 4], a[:, 5]
        if rate is not None:
            sg = rate
            ax = ax * (sg * sg)
            ay = ay * (sg * sg)
            if rate_slope is not None:
                k = sg * rate_slope
                ax += vx * k
                ay += vy * k
            vx = vx * sg
            vy = vy * sg
        if wind is not None:
            vx = vx - wind[0]
            vy = vy - wind[1]
        m = t.shape[0]
        x = np.empty((m, 3))
        u = np.empty((m, 2))
        x[:, :2] = a[:, :2]
        psi = np.arctan2(vy, vx)
        ib = np.minimum(i + (w[:, 0] >= 0.5), self.n - 1)
        x[:, 2] = psi + _TWO_PI * np.round((self._psi[ib] - psi) * _INV_TWO_PI)
        v = np.hypot(vx, vy)
        u[:, 0] = v
        u[:, 1] = np.arctan((ay * vx - vy * ax) / (self._g * v))
        return x, u


def retime_flags(flags: np.ndarray, rate: np.ndarray, rate_slope: np.ndarray | None) -> np.ndarray:
    """Flags of ``z(τ(t))`` from those of ``z(τ)``, ``σ = dτ/dt``, ``σ' = dσ/dτ`` (orders <= 2)."""
    if flags.shape[0] > 3:
        raise ScenarioError(f"flags: re-timing supports derivatives up to order 2, got {flags.shape[0] - 1}")
    out = flags.copy()
    sg = np.asarray(rate, float)[:, None]
    out[1] = flags[1] * sg
    if flags.shape[0] > 2:
        sl = 0.0 if rate_slope is None else np.asarray(rate_slope, float)[:, None]
        out[2] = flags[2] * sg * sg + flags[1] * sg * sl
    return out


def controller_sampler(trajectory: Trajectory, settings: ControllerSettings) -> ReferenceSampler:
    """The :class:`ReferenceSampler` the MPC controllers use: grid ``min(Te, dt_pred, 0.05)``,
    tabulated 60 s past the end plus one horizon."""
    h = np.asarray(settings.stage_dts, float)
    return ReferenceSampler(trajectory, min(float(settings.Te), float(h.min()), 0.05),
                            extra=float(h.sum()) + 60.0)


class WindTiming:
    """Wind-feasible re-timing of the reference: the same path, flown at ``dτ/dt = σ(τ)``.

    Under a wind ``w`` the airspeed needed to fly the reference's ground velocity ``ż`` is
    ``V_w = |ż − w|``; it can exceed the airspeed limit (the paper reference flies at
    24–25 m/s; 5 m/s from the east needs up to 29.5 m/s) and change faster than the
    airspeed-rate limit (turning through the wind at constant ground speed needs
    ``|w| Ψ̇ ≈ 1 m/s²``). The re-timed reference flies an airspeed profile ``V(τ)``:

    * the target is ``clip(V_w, v_min, V_cap)`` with ``V_cap = max(v_max (1 − m), max|ż|)``
      (never stricter than the nominal reference itself);
    * ``V`` is the largest function below the target whose rate is at most
      ``a = max(share · a_max, max|d|ż|/dt|)`` (closed form: two ``minimum.accumulate``
      passes), so it slows down *before* a turn into a tailwind instead of braking
      harder than the aircraft can;
    * ``σ = g(V)/|ż|`` with ``g(V) = θ·w + sqrt((θ·w)² − |w|² + V²)`` the ground speed
      along ``θ = ż/|ż|`` at airspeed ``V``.

    ``σ <= 1`` wherever the target is the nominal ``V_w``; without wind ``σ ≡ 1`` (the
    nominal timing). ``t(τ) = ∫ dτ/σ`` is tabulated for the horizon.

    Parameters
    ----------
    sampler : ReferenceSampler
        Grid of the reference (σ is tabulated on it).
    limits : Limits
    margin : float
        Fraction ``m`` of the maximum airspeed kept in reserve, in [0, 0.5).
    share : float
        Fraction of the airspeed-rate limit given to the re-timed reference, in (0, 1].
    """

    def __init__(self, sampler: ReferenceSampler, limits: Limits, margin: float = 0.02,
                 share: float = 0.8) -> None:
        if not 0 <= margin < 0.5:
            raise ScenarioError(f"margin: expected a fraction in [0, 0.5), got {margin!r}")
        if not 0 < share <= 1:
            raise ScenarioError(f"share: expected a fraction in (0, 1], got {share!r}")
        self.sampler = sampler
        self.limits = limits
        self.margin = float(margin)
        self.share = float(share)
        fl = sampler._flags
        self._tau = sampler.t0 + sampler.h * np.arange(sampler.n)
        sp = np.hypot(fl[1, :, 0], fl[1, :, 1])
        self._speed = np.maximum(sp, 1e-6)
        self._dir = fl[1] / self._speed[:, None]
        inside = self._tau <= sampler.trajectory.tf
        self._v_cap = max(limits.airspeed_max * (1.0 - self.margin), float(sp[inside].max()))
        acc = np.abs(np.gradient(sp, sampler.h))[inside]
        self._accel = max(self.share * limits.airspeed_rate, float(acc.max()))
        self.update(np.zeros(WIND_DIM))

    def update(self, wind: np.ndarray) -> None:
        """Recompute σ(τ), dσ/dτ and t(τ) for a new wind (vectorised)."""
        w = np.asarray(wind, float)
        self.wind = w.copy()
        h = self.sampler.h
        lim = self.limits
        tw = self._dir @ w
        ww = float(w @ w)
        va = np.hypot(self._dir[:, 0] * self._speed - w[0], self._dir[:, 1] * self._speed - w[1])
        target = np.clip(va, lim.airspeed_min, self._v_cap)
        # the envelope's slope per grid step (dτ = h; dt = h/σ, σ <= σ_max)
        sig_max = float(np.max((tw + np.sqrt(np.maximum(tw * tw - ww + target ** 2, 0.0))) / self._speed))
        step = self._accel * h / max(1.0, sig_max)
        i = np.arange(target.size) * step
        fwd = i + np.minimum.accumulate(target - i)
        bwd = -i + np.minimum.accumulate((target + i)[::-1])[::-1]
        V = np.minimum(fwd, bwd)
        g = tw + np.sqrt(np.maximum(tw * tw - ww + V * V, 0.0))
        sig = np.maximum(g / self._speed, 1e-3)
        self.airspeed = V
        self.sigma = sig
        self.sigma_slope = np.gradient(sig, h)
        self._t = np.concatenate([[0.0], np.cumsum(h * 0.5 * (1.0 / sig[1:] + 1.0 / sig[:-1]))])

    def rate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(σ, dσ/dτ)`` at virtual times ``tau``."""
        return (np.interp(tau, self._tau, self.sigma), np.interp(tau, self._tau, self.sigma_slope))

    def advance(self, tau: float, dt: np.ndarray | float) -> np.ndarray:
        """Virtual time(s) reached ``dt`` (real time) after ``tau``."""
        t = np.interp(tau, self._tau, self._t)
        return np.interp(t + np.asarray(dt, float), self._t, self._tau)


def _moved(a: np.ndarray, b: np.ndarray, tol: float) -> bool:
    """``max |a − b| > tol`` for two short vectors."""
    return any(abs(x - y) > tol for x, y in zip(a.tolist(), b.tolist()))


class WindEstimator:
    """Steady-wind estimate from consecutive measurements (ground minus air velocity).

    With ``p`` the horizontal position, ``ψ`` the heading and ``v_a`` the airspeed of two
    measurements ``Te`` apart, the raw estimate is::

        ŵ_raw = (p_k − p_{k−1}) / Te − v̄_a (cos ψ̄, sin ψ̄),   ψ̄, v̄_a: means of the two

    (exact to ``O((ψ̇ Te)²)`` for the 3-DOF plant under a zero-order hold), filtered by a
    first-order low pass of time constant ``time_constant``. Without an initial
    estimate the filter starts as the running mean of the raw estimates (gain
    ``max(dt/τ, 1/n)`` at the n-th): exact from the first one on a noise-free plant, and
    not stuck for seconds at one noisy difference (0.05 m of position noise over
    ``Te = 0.01`` s is ~7 m/s in one raw estimate).

    Parameters
    ----------
    time_constant : float
        Filter time constant [s], > 0.
    """

    #: Shortest time between two measurements that is differenced [s].
    MIN_DT = 1e-6

    def __init__(self, time_constant: float = 2.0) -> None:
        if not np.isfinite(time_constant) or time_constant <= 0:
            raise ScenarioError(f"time_constant: expected a finite number > 0 s, got {time_constant!r}")
        self.time_constant = float(time_constant)
        self.estimate = np.zeros(WIND_DIM)
        self._y: np.ndarray | None = None
        self._yl: list[float] | None = None
        self._started = False

    def reset(self, y0: np.ndarray, initial: np.ndarray | None = None) -> None:
        """Start from measurement ``y0`` with an initial estimate (default zero)."""
        self._y = np.array(y0, float)
        self._yl = None
        self.estimate = np.zeros(WIND_DIM) if initial is None else np.array(initial, float)
        self._started = initial is not None
        self._n = 0

    def continue_from(self, estimate: np.ndarray) -> None:
        """Take ``estimate`` as the filter's state (the next raw estimates are low-passed
        into it, not averaged from scratch); the measurement history is kept."""
        self.estimate = np.array(estimate, float)
        self._started = True
        self._n = 0

    def update(self, y: np.ndarray, dt: float) -> np.ndarray:
        """Fold in measurement ``y`` taken ``dt`` after the previous one; returns the estimate.

        A ``dt`` below :data:`MIN_DT` (a repeated call at the same time, up to rounding)
        is not a measurement period: ``y`` replaces the previous measurement and the
        estimate is unchanged.
        """
        if self._y is None or dt < self.MIN_DT:
            self._y = np.array(y, float)
            self._yl = None
            return self.estimate
        yl = y.tolist()
        yp = self._yl if self._yl is not None else self._y.tolist()
        psi = 0.5 * (yl[2] + yp[2])
        va = 0.5 * (yl[4] + yp[4])
        rx = (yl[0] - yp[0]) / dt - va * math.cos(psi)
        ry = (yl[1] - yp[1]) / dt - va * math.sin(psi)
        self._yl = yl
        if not (math.isfinite(rx) and math.isfinite(ry)):
            return self.estimate
        if not self._started:
            self.estimate = np.array([rx, ry])
            self._started = True
            self._n = 1
        else:
            a = min(1.0, dt / self.time_constant)
            if self._n:                         # still averaging from the start
                self._n += 1
                if 1.0 / self._n > a:
                    a = 1.0 / self._n
                else:
                    self._n = 0
            e = self.estimate
            self.estimate = np.array([e[0] + a * (rx - e[0]), e[1] + a * (ry - e[1])])
        return self.estimate


# --------------------------------------------------------------------------- tracking
class TrackingMPC(Controller):
    """Trajectory-tracking MPC (8.18)–(8.19) of the 3-DOF UAV along a flat reference.

    At time ``t`` the reference is sampled at ``t + k·dt_pred`` (``k = 0..N``), wind-aware
    when ``settings.wind_reference``; the model of every stage is the affine model of a
    Voronoi cell of the :class:`LinearizationTable` (built with step ``dt_pred``): the cell
    of the measured ``(x, u_prev)`` for all stages (``model = "single"``, the chapter) or,
    for stage ``k >= 1``, the cell of the stage's own reference point
    (``"time-varying"``). With ``settings.wind_model`` the wind terms of (8.35) enter the
    affine terms. The terminal weight is the DARE solution of the last stage's cell
    (``terminal = "riccati"``) or zero (``"none"``, the literal (8.18)). The rate limit
    holds between consecutive commands (``|Δu| <= rate·Te``) and, within the plan,
    between stages (``rate·dt_pred``).

    Parameters
    ----------
    trajectory : Trajectory
        Reference (3-DOF UAV flat system).
    limits : Limits
        Input boxes and rate limits.
    settings : ControllerSettings
        Tuning (Te, horizon, Q, R, prediction_dt, terminal, wind_model, wind_reference,
        n_lin, model, discretization).
    wind : Wind, optional
        The wind, when known (e.g. in simulation); default: estimated by a
        :class:`WindEstimator` from the measurements.
    wind_filter_s : float, optional
        Time constant of the wind estimator [s]; default ``settings.wind_filter_s``.
    wind_tol : float
        The linearization table is rebuilt along the wind-aware reference when the wind
        used for the reference moves more than this from the table's [m/s].
    osqp_settings : dict, optional
        Overrides of :data:`DEFAULT_OSQP`.

    Attributes
    ----------
    table : LinearizationTable
    mpc : LinearMPC
    wind_estimate : ndarray (2,)
        Wind used at the last step.
    last_solution : MPCSolution or None
    last_reference : (ndarray (N + 1, 3), ndarray (N + 1, 2)) or None
        The reference of the last step over the horizon (wind-aware, re-timed).
    info : StepInfo
    record : dict of str → ndarray
        Per-step values the simulator stores as extras: ``wind_estimate (2,)``, and the
        reference actually used, ``x_ref_used (3,)`` and ``u_ref_used (2,)`` (wind-aware,
        re-timed).
    """

    name = "tracking"

    def __init__(self, trajectory: Trajectory, limits: Limits | None = None,
                 settings: ControllerSettings | None = None, *, wind: Wind | None = None,
                 wind_filter_s: float | None = None, wind_tol: float = 0.2,
                 osqp_settings: dict[str, Any] | None = None) -> None:
        self.trajectory = trajectory
        self.limits = limits = Limits() if limits is None else limits
        self.settings = s = ControllerSettings() if settings is None else settings
        sys_ = trajectory.system
        if (sys_.n_x, sys_.n_u) != (3, 2):
            raise ScenarioError(f"trajectory.system: TrackingMPC needs the 3-state, 2-input UAV "
                                f"model, got n_x={sys_.n_x}, n_u={sys_.n_u}")
        self.Te = float(s.Te)
        self.N = N = int(s.horizon)
        self.h = h = np.asarray(s.stage_dts, float)         # step of every stage
        self.dt = float(h[0])
        self.Q = np.asarray(s.Q, float)
        self.R = np.asarray(s.R, float)
        # one table per distinct step; all share the points (and the Voronoi cells)
        steps = sorted(set(h.tolist()))
        self.tables = {dt: LinearizationTable(trajectory, s.n_lin, dt, s.discretization)
                       for dt in steps}
        self.table = self.tables[float(h[0])]
        self._groups = [(self.tables[dt], np.flatnonzero(h == dt)) for dt in steps]
        self._h_col = h.copy()
        self._uav = _plain_uav(sys_)
        self.sampler = controller_sampler(trajectory, s)
        rate = np.asarray(limits.du_max, float)
        rw = np.asarray(s.rate_weight, float)
        hp = h[:-1, None]                                    # time between u_{k−1} and u_k
        self.mpc = LinearMPC(3, 2, N, self.Q, self.R, limits.u_min, limits.u_max,
                             P=None if s.terminal == "riccati" else np.zeros((3, 3)),
                             du_first=rate * self.Te, du_stage=rate * hp,
                             du_weight=rw / hp, du_weight_first=rw / self.Te,
                             angle_states=sys_.angle_states, steps_per_stage=h / self.Te,
                             rate_penalty=s.rate_penalty, osqp_settings=osqp_settings)
        self._A = np.empty((N, 3, 3))
        self._B = np.empty((N, 3, 2))
        self._E = np.empty((N, 3, WIND_DIM))
        self._d0 = np.empty((N, 3))
        self._known_wind = None if wind is None else wind.vector
        self._estimator = WindEstimator(s.wind_filter_s if wind_filter_s is None else wind_filter_s)
        if not np.isfinite(wind_tol) or wind_tol < 0:
            raise ScenarioError(f"wind_tol: expected a finite number >= 0 m/s, got {wind_tol!r}")
        self.wind_tol = float(wind_tol)
        self._offsets = np.concatenate([[0.0], np.cumsum(h)])
        self.timing = (WindTiming(self.sampler, limits)
                       if s.timing == "wind-feasible" and s.wind_reference else None)
        self._tau = trajectory.t0
        self._u_prev = np.array([limits.u_min[0], 0.0])
        self._zero_w = np.zeros(WIND_DIM)
        self.wind_estimate = np.zeros(WIND_DIM)
        self.last_solution: MPCSolution | None = None
        self.last_reference: tuple[np.ndarray, np.ndarray] | None = None
        self.info = StepInfo(horizon=N)
        self.rebuilds = 0
        self.record: dict[str, np.ndarray] = {}
        self._cells: np.ndarray | None = None
        self._P: np.ndarray | None = None
        self._feat_x = np.empty((N, 3))
        self._feat_u = np.empty((N, 2))

    # --- Controller interface ------------------------------------------------------------
    def reset(self, t0: float, y0: np.ndarray, u0: np.ndarray) -> None:
        """Start a run at ``t0`` from measurement ``y0`` with applied input ``u0``."""
        y0 = np.asarray(y0, float)
        self._u_prev = np.clip(np.asarray(u0, float)[:2], self.limits.u_min, self.limits.u_max)
        if self._known_wind is not None:
            self._estimator.reset(y0, self._known_wind)
        else:
            self._estimator.reset(y0)
        self.mpc.reset()
        self._cells = None
        self._tau = float(t0)
        self._t_prev: float | None = float(t0)
        self.last_solution = None
        self.info = StepInfo(tau=float(t0), horizon=self.N)

    def carry_wind(self, estimate: np.ndarray) -> None:
        """Continue from a wind estimate (a controller taking over mid-flight, e.g. at a
        replanning switch): call after :meth:`reset`; without it the first step would fly
        the no-wind reference until the estimator has differenced two measurements."""
        if self._known_wind is None:
            self._estimator.continue_from(estimate)

    def _u_end(self, u_ref: np.ndarray, n: int) -> np.ndarray | None:
        """Stage-end inputs of the expansion about the reference (``reference_input``):
        ``u_ref[..., 1:n+1, :]`` when it is interpolated, ``None`` when it is held."""
        return u_ref[..., 1:n + 1, :] if self.settings.reference_input == "linear" else None

    def _one_step(self, x: np.ndarray, u: np.ndarray, w: np.ndarray,
                  u_end: np.ndarray | None = None) -> np.ndarray:
        """``f^d`` of every stage with its own step, ``(N, 3)`` (input ramped to ``u_end``
        when given)."""
        sys_ = self.trajectory.system
        d = w if (w[0] != 0.0 or w[1] != 0.0) else None
        method = self.settings.discretization
        if self._uav:
            return _uav_step(sys_, x, u, self._h_col, method, d, u_end)  # type: ignore[arg-type]
        if len(self._groups) == 1:
            return discretize(sys_, x, u, self.dt, method, d, u_end)
        out = np.empty_like(x)
        for tab, ks in self._groups:
            out[ks] = discretize(sys_, x[ks], u[ks], tab.dt, method, d,
                                 None if u_end is None else u_end[ks])
        return out

    def _wind(self, t: float, y: np.ndarray, dt: float) -> np.ndarray:
        if self._known_wind is not None:
            return self._known_wind
        return self._estimator.update(y, dt)

    def _update_wind(self, t: float, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """The wind of this step; the tables (and the timing) are rebuilt when it moved.

        Returns ``(w, w_ref, w_mod, dt)``: the estimate (or the known wind), the winds of
        the reference and of the prediction model (zero where the settings leave them
        out) and the time since the previous step. Shared with :mod:`flatmpc.pathmpc`.
        """
        s = self.settings
        dt = t - self._t_prev if self._t_prev is not None else 0.0
        self._t_prev = t
        w = self._wind(t, y, dt)
        self.wind_estimate = w
        w_ref = w if s.wind_reference else self._zero_w
        w_mod = w if s.wind_model else self._zero_w
        table = self.table
        timing = self.timing
        if timing is not None:
            if _moved(w_ref, timing.wind, self.wind_tol):
                timing.update(w_ref)
                fl = retime_flags(table.flags_nominal, *timing.rate(table.times))
                for tab in self.tables.values():
                    tab.rebuild(w_ref, fl)
                self.rebuilds += 1
                self._cells = None
        elif _moved(w_ref, table.wind, self.wind_tol):
            for tab in self.tables.values():
                tab.rebuild(w_ref)
            self.rebuilds += 1
            self._cells = None
        return w, w_ref, w_mod, dt

    def step(self, t: float, y: np.ndarray) -> np.ndarray:
        """Command ``(v_a, Φ)`` for measurement ``y = (x, y, Ψ, h, v_a, Φ)`` at time ``t``."""
        s = self.settings
        w, w_ref, w_mod, dt = self._update_wind(t, y)
        table = self.table
        timing = self.timing
        if timing is not None:
            taus = timing.advance(self._tau, dt + self._offsets)   # τ now and at the stages
            tau = float(taus[0])
            sg, sl = timing.rate(taus)
            x_ref, u_ref = self.sampler.reference(taus, w_ref, sg, sl)
        else:
            tau = t
            x_ref, u_ref = self.sampler.reference(t + self._offsets, w_ref)
        self._tau = tau
        x = y[:3]
        N = self.N
        if s.model == "time-varying" and N > 1:
            cells = table.select_stages(x, self._u_prev, x_ref, u_ref, self._feat_x, self._feat_u)
            changed = self._cells is None or not np.array_equal(cells, self._cells)
        else:
            j = table.select_one(x, self._u_prev,
                                 None if self._cells is None else int(self._cells[0]))
            changed = self._cells is None or j != self._cells[0]
            cells = self._cells if not changed else np.full(N, j)
        if changed:
            self._cells = cells
            for tab, ks in self._groups:
                ck = cells[ks]
                self._A[ks] = tab.A[ck]
                self._B[ks] = tab.B[ck]
                self._E[ks] = tab.E[ck]
                self._d0[ks] = tab.d[ck] + tab.branch_shift(ck, x_ref[ks])
            if s.terminal == "riccati":
                last = self.tables[float(self.h[-1])]
                self._P = last.terminal_costs(self.Q, self.R)[cells[-1]]
        P = self._P if (changed and s.terminal == "riccati") else None
        if s.affine == "reference":
            # expansion about the reference: c_k = f^d(x_k^ref, u_k^ref, w) − x_{k+1}^ref
            fd = self._one_step(x_ref[:N], u_ref[:N], w_mod, self._u_end(u_ref, N))
            fd -= x_ref[1:]
            sol = self.mpc.solve(x, self._u_prev, self._A, self._B, None, x_ref, u_ref[:N], P=P,
                                 model_changed=changed, c=fd)
        else:
            d = self._d0 + self._E @ (w_mod - table.wind)
            sol = self.mpc.solve(x, self._u_prev, self._A, self._B, d, x_ref, u_ref[:N], P=P,
                                 model_changed=changed)
        u = sol.u[0].copy()
        self._u_prev = u
        self.last_solution = sol
        self.record = {"wind_estimate": w, "x_ref_used": x_ref[0], "u_ref_used": u_ref[0]}
        self.last_reference = (x_ref, u_ref)
        self.info = StepInfo(tau=tau, cell=int(cells[0]), solve_s=sol.solve_s,
                             status=sol.status, horizon=N)
        return u
