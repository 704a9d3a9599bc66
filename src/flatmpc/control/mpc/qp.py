"""The QP core of every MPC mode: a linear MPC with a time-varying affine model, described
once as a sparse QP and solved by OSQP or, condensed, by DAQP.

:class:`LinearMPC` is set up once; each call to :meth:`LinearMPC.solve` only updates the
bounds (and the matrix values when the model or the terminal weight changed),
warm-starts from the previous solution and solves. The solver is ``qp_solver``: OSQP on
the sparse QP below, or DAQP on the same QP condensed to its inputs
(:class:`~flatmpc.control.mpc.condensed.CondensedQP`, built from the very matrices
given to OSQP). :meth:`LinearMPC.objective` evaluates
the QP's own cost for a plan, which the ``speed`` mode's α search compares.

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
A failed DAQP solve (its exit flag names why) takes the fallback below. At OSQP's
iteration limit (``max_iter``, which bounds the step's worst-case time) its
last iterate is applied if finite (:attr:`SolverStatus.MAX_ITER`, counted in
:attr:`LinearMPC.status_counts`): ADMM's iterate after hundreds of iterations is close to
the optimum and, projected onto the bounds like every command, is a better command than
the previous plan.
When OSQP returns no usable solution (infeasible, non-finite, ...), no garbage reaches the
plant: the input of the last successful plan for the current time
(the plan shifted by the steps elapsed since, :attr:`SolverStatus.FALLBACK_SHIFT`) is
applied; once that plan is exhausted (or if there never was one), the reference input
(:attr:`SolverStatus.FALLBACK_REF`). Either is projected onto the current box and rate
limits. Failures are counted in :attr:`LinearMPC.failures`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp

from flatmpc.control.base import SolverStatus
from flatmpc.control.mpc.condensed import CondensedQP
from flatmpc.errors import ScenarioError, SolverError

__all__ = ["DEFAULT_OSQP", "LinearMPC", "MPCSolution", "QP_SOLVERS", "SOLVED_STATUSES"]


#: OSQP settings used unless overridden (deviation variables: absolute tolerances in m, rad).
#: The termination test every 10 iterations and the limit of 150 are the defaults of
#: ``controller.osqp_check_termination`` and ``controller.osqp_max_iter``
#: (:class:`~flatmpc.settings.controller.ControllerSettings` has why).
DEFAULT_OSQP: dict[str, Any] = {
    "verbose": False,
    "eps_abs": 1e-4,
    "eps_rel": 1e-4,
    "max_iter": 150,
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

#: The QP solvers: OSQP on the sparse QP, DAQP on the condensed one
#: (:mod:`flatmpc.control.mpc.condensed`).
QP_SOLVERS = ("osqp", "daqp")

#: :class:`~flatmpc.control.base.SolverStatus` codes of a plan computed by OSQP (usable).
SOLVED_STATUSES = (SolverStatus.OK, SolverStatus.INACCURATE, SolverStatus.MAX_ITER)


def _csc_positions(M: sp.csc_matrix, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Positions in ``M.data`` of the entries ``(rows, cols)`` (any shape, all in the
    structure of ``M``, whose indices are sorted), so that their values can be updated
    in place."""
    r, c = np.asarray(rows, int), np.asarray(cols, int)
    pos = [M.indptr[cj] + np.searchsorted(M.indices[M.indptr[cj]:M.indptr[cj + 1]], ri)
           for ri, cj in zip(r.ravel().tolist(), c.ravel().tolist())]
    return np.array(pos, int).reshape(r.shape)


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
        A :class:`~flatmpc.control.base.SolverStatus` code.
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
    coupled_states : sequence of (int, int)
        State pairs whose stage weight may be non-diagonal: their off-diagonal entries
        are in the QP's structure, so :meth:`solve`'s ``Q_stage`` can set them (e.g. the
        position weight in the frame of the path). Default none.
    steps_per_stage : float or array_like (N,)
        Calls to :meth:`solve` per prediction stage (``dt_pred / Te``), uniform or per
        stage; used by the fallback to shift the last plan in time.
    osqp_settings : dict, optional
        Overrides of :data:`DEFAULT_OSQP` (``qp_solver = "osqp"``).
    qp_solver : {"daqp", "osqp"}
        DAQP on the QP condensed to the inputs (default), or OSQP on the sparse QP
        (:attr:`~flatmpc.settings.controller.ControllerSettings.qp_solver`).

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
                 coupled_states: tuple[tuple[int, int], ...] = (),
                 osqp_settings: dict[str, Any] | None = None, qp_solver: str = "daqp") -> None:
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
        pairs = []
        for pr_ in coupled_states:
            i, j = (int(v) for v in pr_)
            if not (0 <= i < nx and 0 <= j < nx and i != j):
                raise ScenarioError(f"coupled_states: expected pairs of distinct state indices "
                                    f"in [0, {nx}), got {coupled_states!r}")
            pairs.append((min(i, j), max(i, j)))
        self.coupled_states = tuple(sorted(set(pairs)))
        self._Q_stage = np.diag(self.Q)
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
        if qp_solver not in QP_SOLVERS:
            raise ScenarioError(f"controller.qp_solver: expected one of {', '.join(QP_SOLVERS)}, "
                                f"got {qp_solver!r}")
        self.qp_solver = qp_solver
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
        """Set up the QP once: its variables, cost, constraints, the OSQP workspace and
        the per-step buffers (:meth:`solve` then only updates values)."""
        nx, nu, N = self.n_x, self.n_u, self.N
        ns = self._soft_idx.size
        # variable offsets: states δx_1..δx_N, inputs δu_0..δu_{N−1}, slacks
        self._ox, self._ou, self._os = 0, N * nx, N * nx + N * nu
        self.n_var = self._os + N * ns
        Pcsc, q = self._build_cost(P0)
        Acsc = self._build_constraints()
        self._setup_solver(Pcsc, q, Acsc)
        self._allocate_work()

    def _build_cost(self, P0: np.ndarray) -> tuple[sp.csc_matrix, np.ndarray]:
        """The cost's pattern and values (upper triangle, CSC) and its linear term, with
        the positions of the terminal and stage weights that later updates rewrite."""
        nx, nu, N = self.n_x, self.n_u, self.N
        ns = self._soft_idx.size
        ox, ou, os_, nvar = self._ox, self._ou, self._os, self.n_var
        pr: list[np.ndarray] = []
        pc: list[np.ndarray] = []
        pv: list[np.ndarray] = []
        idx = np.arange(N - 1)
        for i in range(nx):      # stages 1..N−1, diagonal Q
            col = ox + idx * nx + i
            pr.append(col)
            pc.append(col)
            pv.append(np.full(N - 1, 2.0 * self.Q[i]))
        for i, j in self.coupled_states:          # stage off-diagonals (set by Q_stage)
            pr.append(ox + idx * nx + i)
            pc.append(ox + idx * nx + j)
            pv.append(np.full(N - 1, np.nan))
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
        self._p_term_pos = _csc_positions(Pcsc, base + iu, base + ju)
        self._p_term_iu, self._p_term_ju = iu, ju
        si = [(i, i) for i in range(nx)] + list(self.coupled_states)
        self._q_stage_i = np.array([a for a, _ in si], int)
        self._q_stage_j = np.array([b for _, b in si], int)
        st = ox + idx[:, None] * nx                        # first variable of stages 1..N−1
        self._q_stage_pos = _csc_positions(Pcsc, st + self._q_stage_i, st + self._q_stage_j)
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
        return Pcsc, q

    def _build_constraints(self) -> sp.csc_matrix:
        """The constraint matrix (dynamics, input box, input rates, soft state bounds) with
        the positions of the model blocks that later updates rewrite, and its bounds."""
        nx, nu, N = self.n_x, self.n_u, self.N
        nr, ns = self._rate_idx.size, self._soft_idx.size
        ox, ou, os_, nvar = self._ox, self._ou, self._os, self.n_var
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
        return Acsc

    def _setup_solver(self, Pcsc: sp.csc_matrix, q: np.ndarray, Acsc: sp.csc_matrix) -> None:
        """The solver set up once on the problem (later steps only update it): OSQP on
        the sparse QP, or DAQP on the QP condensed from it (``qp_solver``)."""
        self._condensed: CondensedQP | None = None
        if self.qp_solver == "daqp":
            self._solver = None
            self._last_res = None
            self._condensed = CondensedQP(Pcsc, q, Acsc, self._l, self._u, self.N * self.n_x,
                                          self._r_dyn)
            self._rho0 = 0.0
            return
        self._solver = osqp.OSQP()
        self._last_res: Any = None
        try:
            self._solver.setup(Pcsc, q, Acsc, np.maximum(self._l, -1e30), np.minimum(self._u, 1e30),
                               **self._settings)
        except (ValueError, TypeError, osqp.OSQPException) as e:
            raise SolverError(f"OSQP setup failed: {e}") from None
        #: OSQP's step size ρ as set up (its adaptive ρ moves it; :meth:`reset` restores it)
        self._rho0 = self._rho()

    def _allocate_work(self) -> None:
        """Per-step work buffers and views, so that no step allocates a matrix."""
        nx, nu, N = self.n_x, self.n_u, self.N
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

    def set_input_limits(self, u_min: Any, u_max: Any, du_first: Any, du_stage: Any) -> None:
        """Replace the input box and the rate limits (e.g. after a change of the input's
        coordinates); they take effect at the next :meth:`solve`.

        The arguments are those of the constructor; the inputs with a rate limit between
        stages (finite ``du_stage``) must stay the same.
        """
        nu, N = self.n_u, self.N
        lo = _vecarg("u_min", u_min, nu)
        hi = _vecarg("u_max", u_max, nu)
        if np.any(lo > hi):
            raise ScenarioError(f"u_min, u_max: expected u_min <= u_max, got {lo.tolist()}, {hi.tolist()}")
        first = _vecarg("du_first", du_first, nu, allow_inf=True, default=np.inf, lo=0.0)
        stage = _stagearg("du_stage", du_stage, max(N - 1, 0), nu, allow_inf=True, default=np.inf)
        if not np.array_equal(np.flatnonzero(np.any(np.isfinite(stage), axis=0)), self._rate_idx):
            raise ScenarioError("du_stage: the inputs with a rate limit cannot change after set-up")
        self.u_min, self.u_max, self.du_first, self.du_stage = lo, hi, first, stage
        self._neg_ds = np.maximum(-stage[:, self._rate_idx], -_INF)
        self._pos_ds = np.minimum(stage[:, self._rate_idx], _INF)

    # --- state -------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the previous plan and warm start, and restore OSQP's step size ρ (start
        of a run): a run after a reset solves as a new controller's would, whatever ρ the
        adaptive ρ had reached in the run before."""
        self._plan: np.ndarray | None = None
        self._since = 0
        if self._condensed is not None:
            self._condensed.cold_start()
            return
        self._solver.warm_start(x=np.zeros(self.n_var), y=np.zeros(self.n_con))
        if self._rho() != self._rho0:
            self._solver.update_settings(rho=self._rho0)

    def _rho(self) -> float:
        """OSQP's current step size ρ (the setting's, where the extension is not reachable)."""
        core = getattr(self._solver, "_solver", None)
        return float(core.get_settings().rho) if hasattr(core, "get_settings") \
            else float(self._settings.get("rho", 0.1))

    # --- the step ----------------------------------------------------------------------------
    def stage0_bounds(self, u_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the command ``u_0``: the box intersected with ``u_prev ± du_first``."""
        up = np.minimum(np.maximum(u_prev, self.u_min), self.u_max)
        return (np.maximum(self.u_min, up - self.du_first), np.minimum(self.u_max, up + self.du_first))

    def solve(self, x0: np.ndarray, u_prev: np.ndarray, A: np.ndarray, B: np.ndarray,
              d: np.ndarray | None, x_ref: np.ndarray, u_ref: np.ndarray,
              P: np.ndarray | None = None, model_changed: bool | None = None,
              c: np.ndarray | None = None, check_P: bool = True,
              Q_stage: np.ndarray | None = None) -> MPCSolution:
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
        check_P : bool
            Validate a new ``P`` (shape, finite, symmetric); ``False`` for a caller whose
            ``P`` is symmetric by construction (the Riccati weights).
        Q_stage : ndarray (n_x, n_x), optional
            New stage weight of stages 1..N−1 (symmetric; its off-diagonal entries must be
            zero except for the ``coupled_states``); values updated only if it differs.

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
            self._P_term = self._check_P(P) if check_P else np.array(P, float)
            self._Px[self._p_term_pos] = (2.0 * self._scale) * self._P_term[self._p_term_iu, self._p_term_ju]
            upd["Px"] = self._Px
        if Q_stage is not None and not np.array_equal(Q_stage, self._Q_stage):
            self._Q_stage = np.array(Q_stage, float)
            if self._q_stage_pos.size:
                self._Px[self._q_stage_pos] = (2.0 * self._scale) * \
                    self._Q_stage[self._q_stage_i, self._q_stage_j]
            upd["Px"] = self._Px
        dx0, lo0, hi0 = self._fill_vectors(x0, u_prev, x_ref, u_ref, d, c)
        if self._has_rate_cost:
            upd["q"] = self._q
        self._solver_update(upd.get("q"), upd.get("Px"), upd.get("Ax"))
        st, sol, iters, stxt = self._solver_solve()
        if st in _OK and sol is not None and np.isfinite(sol[: self._n_xu]).all():
            xs = np.empty((N + 1, nx))
            xs[0] = x_ref[0] + dx0
            np.add(x_ref[1:], sol[: N * nx].reshape(N, nx), out=xs[1:])
            us = u_ref + sol[N * nx: self._n_xu].reshape(N, nu)
            np.minimum(np.maximum(us[0], lo0, out=us[0]), hi0, out=us[0])
            status = (SolverStatus.OK if st == _SOLVED else
                      SolverStatus.MAX_ITER if st == _MAX_ITER else SolverStatus.INACCURATE)
            out = MPCSolution(us, xs, status, time.perf_counter() - t_start, iters, stxt)
            self.adopt_plan(out)
        else:
            out = self._fallback(dx0, x_ref, lo0, hi0, u_ref, t_start, iters, stxt)
        self.status_counts[out.status] = self.status_counts.get(out.status, 0) + 1
        return out

    def _fill_vectors(self, x0: np.ndarray, u_prev: np.ndarray, x_ref: np.ndarray,
                      u_ref: np.ndarray, d: np.ndarray | None, c: np.ndarray | None,
                      keep_residual: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Write the QP's vectors ``l, u`` and the rate terms of ``q`` (in place) for a
        reference, with the stage models of the last :meth:`solve`; returns ``(dx0, lo0,
        hi0)``, the wrapped initial error and the command's bounds. ``keep_residual``
        stores the residual for the fallback (not for :meth:`cost_gradient`'s probes)."""
        N, nx = self.N, self.n_x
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
        if keep_residual:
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
        return dx0, lo0, hi0

    def objective(self, sol: MPCSolution, x_ref: np.ndarray, u_ref: np.ndarray,
                  u_prev: np.ndarray) -> float:
        """The QP's cost of the plan ``sol`` for the reference it was solved with.

        The state, terminal, input and input-rate terms of the module's objective (in the
        weights' own units, not OSQP's scaled ones); the slack terms are left out (they
        are zero whenever the soft state box holds). Angle errors are wrapped to
        (−π, π]. Used to compare plans for different references (the ``speed`` mode's α
        search).

        Parameters
        ----------
        sol : MPCSolution
            A plan of this QP.
        x_ref : ndarray (N + 1, n_x)
        u_ref : ndarray (N, n_u)
            The reference given to :meth:`solve`.
        u_prev : ndarray (n_u,)
            The previous input given to :meth:`solve`.
        """
        N = self.N
        ex = sol.x[1:] - x_ref[1:N + 1]
        for i in self.angle_states:
            ex[:, i] = np.pi - np.mod(np.pi - ex[:, i], _TWO_PI)
        J = float(np.einsum("ki,ij,kj->", ex[:-1], self._Q_stage, ex[:-1]))
        eN = ex[-1]
        J += float(eN @ self._P_term @ eN)
        du = sol.u - u_ref[:N]
        J += float(np.einsum("ki,ki,i->", du, du, self.R))
        return J + self._rate_cost(sol.u, u_ref, u_prev)

    def _rate_cost(self, u: np.ndarray, u_ref: np.ndarray, u_prev: np.ndarray) -> float:
        """The input-rate terms of :meth:`objective` for the inputs ``u (N, n_u)``."""
        N = self.N
        up = np.minimum(np.maximum(u_prev, self.u_min), self.u_max)
        first = u[0] - up
        J = 0.0
        if N > 1:
            moves = u[1:] - u[:-1]
            if self.rate_penalty == "deviation":
                dur = u_ref[1:N] - u_ref[:N - 1]
                moves -= dur
                first -= dur[0] / self.steps_per_stage[0]
            J = float(np.sum(moves * moves * self.du_weight))
        return J + float(first @ (first * self.du_weight_first))

    def cost_gradient(self, sol: MPCSolution, x0: np.ndarray, u_prev: np.ndarray,
                      u_ref: np.ndarray,
                      side: tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None],
                      eps: float) -> float:
        """``dJ*/dθ`` of the solve just made, for a reference that depends on a scalar θ
        (the ``speed`` mode's α), by the envelope theorem: no second QP.

        At a solution ``(z*, y*)`` of the QP, ``dJ*/dθ = ∂J/∂θ − y*ᵀ ∂b/∂θ`` with the
        deviations ``z*`` held: ``J`` is :meth:`objective` (of its terms only the
        input-rate ones move) and ``b`` the bounds, the upper one of a row whose dual is
        positive and the lower one else (OSQP's signs; the duals are in OSQP's units,
        ``scale · J``). The data's θ-derivative is the forward difference from the solve's
        data (still in place: call this right after :meth:`solve`) to those of the
        reference ``side = (x_ref, u_ref, d, c)`` at θ + eps, as :meth:`solve` takes them,
        with the same stage models; the rate terms, quadratic in the data, are differenced
        centrally along it. Exact for a QP whose active set does not change within eps,
        up to the data's own O(eps) curvature.

        Parameters
        ----------
        sol : MPCSolution
            The plan of the solve just made (status OK, MAX_ITER or INACCURATE).
        x0, u_prev : ndarray
            Its measured state and previous input.
        u_ref : ndarray (N, n_u)
            Its input reference.
        side : tuple (x_ref, u_ref, d, c)
            The reference at θ + eps.
        eps : float
            Step of the difference, > 0.
        """
        N = self.N
        y = self._solution("cost_gradient")[1]
        upper = y > 0.0
        b0 = np.where(upper, self._u, self._l)
        xr, ur, d_s, c_s = side
        ur = ur[:N]
        self._fill_vectors(x0, u_prev, xr, ur, d_s, c_s, keep_residual=False)
        b1 = np.where(upper, self._u, self._l)
        # the rate terms are quadratic in u_ref (with large weights): difference them
        # centrally along the data's direction, exact for the linearised data
        dus = sol.u - u_ref[:N]
        back = 2.0 * u_ref[:N] - ur
        Jr = self._rate_cost(ur + dus, ur, u_prev) - self._rate_cost(back + dus, back, u_prev)
        return (0.5 * Jr - float(y @ (b1 - b0)) / self._scale) / eps

    def _solution(self, caller: str) -> tuple[np.ndarray, np.ndarray]:
        """The solver's last primal and dual iterate ``(x, y)`` (OSQP's as views, not to
        be written; DAQP's solution and the full QP's multipliers)."""
        if self._condensed is not None:
            return self._condensed.solution, self._condensed.duals()
        core = getattr(self._solver, "_solver", None)
        if core is not None and hasattr(core, "solution"):
            return np.asarray(core.solution.x), np.asarray(core.solution.y)
        if self._last_res is None:
            raise SolverError(f"{caller}: no solve yet")
        return np.asarray(self._last_res.x), np.asarray(self._last_res.y)

    def iterate(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the solver's last primal and dual iterate ``(x, y)`` (after a solve)."""
        x, y = self._solution("iterate")
        return np.array(x, float), np.array(y, float)

    def adopt_plan(self, sol: MPCSolution) -> None:
        """Make ``sol`` (a solved plan of this QP) the plan a later failed solve shifts
        (the fallback): for a caller that solved other problems after the one it applies."""
        if sol.status in SOLVED_STATUSES:
            self._plan = sol.u
            self._since = 0

    def cold_start(self) -> tuple[np.ndarray, np.ndarray]:
        """The zero iterate (what a failed solve leaves as the next warm start)."""
        return np.zeros(self.n_var), np.zeros(self.n_con)

    def warm_start(self, x: np.ndarray, y: np.ndarray) -> None:
        """Start OSQP's next solve from ``(x, y)`` (an :meth:`iterate` of this QP): for
        a caller that solves several nearby problems per step (the ``speed`` mode's probes
        each start from the same point, not from the previous probe's solution). DAQP
        starts from its last working set whatever is given (an active-set method is exact
        from any start; the start only changes its iteration count)."""
        if self._condensed is not None:
            return
        self._solver.warm_start(x=x, y=y)

    def _solver_update(self, q: np.ndarray | None, Px: np.ndarray | None, Ax: np.ndarray | None) -> None:
        """Push ``l, u`` (always), ``q``, ``Px``, ``Ax`` (when given) to the solver (DAQP's
        condensed QP re-condenses on new matrices).

        ``l, u`` hold no infinities (they are capped at ±1e30, OSQP's infinity, at set-up),
        so the extension's update is called directly when available.
        """
        if self._condensed is not None:
            self._condensed.update(q=self._q if q is None else q, Px=Px, Ax=Ax, l=self._l,
                                   u=self._u)
            return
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

    def _solver_solve(self) -> tuple[int, np.ndarray | None, int, str]:
        """Run the solver once: ``(status_val, x, iterations, status text)`` (DAQP's
        result in OSQP's status values: solved, or a failure).

        Calls the extension object directly when available (the Python wrapper's result
        namespace costs about as much as the solve itself on these small problems).
        """
        if self._condensed is not None:
            flag, z, iters, text = self._condensed.solve()
            return (_SOLVED if flag > 0 else -1), z, iters, "" if flag > 0 else text
        core = getattr(self._solver, "_solver", None)
        if core is not None and hasattr(core, "solution"):
            core.solve()
            info = core.info
            return int(info.status_val), core.solution.x, int(info.iter), ""
        res = self._solver.solve(raise_error=False)
        self._last_res = res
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
        if self._condensed is not None:
            self._condensed.cold_start()
        else:
            self._solver.warm_start(x=np.zeros(self.n_var), y=np.zeros(self.n_con))
        return MPCSolution(us, xs, status, time.perf_counter() - t_start, iters, stxt or "failed")

