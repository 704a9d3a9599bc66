"""The prediction problem every MPC mode shares: its description, its models and its horizons.

:class:`Problem`
    What the QPs of a controller are made of, built once from the settings and the limits
    (as acados' OCP object describes a problem before a solver is generated): the
    dimensions from the :class:`~flatmpc.models.flat.FlatSystem`, the weights, the input box and
    the rate limits per stage, the stage steps, the terminal cost, and an optional speed
    factor α as an extra input (``speed-linear``). :meth:`Problem.qp` builds the
    :class:`~flatmpc.control.mpc.qp.LinearMPC` of any horizon length.
:class:`Models`
    The linearization tables of (8.7)–(8.14) (one per distinct stage step; all share the
    points and so the Voronoi cells of (8.15)–(8.17)), the reference sampler and the
    wind-feasible timing, rebuilt along the wind-aware reference when the wind estimate
    moves.
:class:`Horizon`
    One QP of ``n`` stages with its model buffers: it selects the cells, discretises the
    model along the reference, builds the affine terms and solves. Every mode's plan is a
    sequence of :meth:`Horizon.reference` and :meth:`Horizon.solve` calls.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from flatmpc.errors import ScenarioError
from flatmpc.settings.limits import Limits
from flatmpc.control.mpc.discretize import WIND_DIM, discretize
from flatmpc.control.mpc.linearization import LinearizationTable
from flatmpc.models.uav3dof import closed_form_step, is_builtin_uav
from flatmpc.settings.controller import ControllerSettings
from flatmpc.planning.trajectory import Trajectory
from flatmpc.control.mpc.varsampling import alpha_linearization
from flatmpc.control.mpc.qp import LinearMPC, MPCSolution
from flatmpc.control.mpc.reference import ReferenceSampler, WindTiming, controller_sampler, retime_flags

__all__ = ["Horizon", "Models", "Problem"]


def _moved(a: np.ndarray, b: np.ndarray, tol: float) -> bool:
    """``max |a − b| > tol`` for two short vectors."""
    return any(abs(x - y) > tol for x, y in zip(a.tolist(), b.tolist()))


class Problem:
    """The description of a controller's QPs, built once.

    Parameters
    ----------
    system : FlatSystem
        The prediction model (its ``n_x``, ``n_u`` and ``angle_states``).
    limits : Limits
        Input box and rate limits (one per input of ``system``).
    settings : ControllerSettings
        ``Te``, ``horizon``, ``stage_dts``, ``Q``, ``R``, ``rate_weight``, ``terminal``,
        ``rate_penalty``, and for the α input ``alpha_bounds`` and ``alpha_weight``.
    alpha_column : {None, "taylor", "chapter"}
        With a form, the QP gains the speed factor α as an extra input per stage
        (bounds ``alpha_bounds``, cost ``alpha_weight (α − 1)²``, no rate limit) whose
        model column is ``B2`` of (8.29) in that form.
    osqp_settings : dict, optional
        Overrides of :data:`~flatmpc.control.mpc.qp.DEFAULT_OSQP`.
    """

    def __init__(self, system: Any, limits: Limits, settings: ControllerSettings, *,
                 alpha_column: str | None = None,
                 osqp_settings: dict[str, Any] | None = None) -> None:
        self.system = system
        self.n_x, self.n_u = int(system.n_x), int(system.n_u)
        if len(limits.u_min) != self.n_u:
            raise ScenarioError(f"limits: {len(limits.u_min)} inputs, but the model "
                                f"{type(system).__name__} has n_u = {self.n_u}")
        for field, v, n, what in (("controller.Q", settings.Q, self.n_x, "state"),
                                  ("controller.R", settings.R, self.n_u, "input"),
                                  ("controller.rate_weight", settings.rate_weight, self.n_u, "input")):
            if np.size(v) != n:
                raise ScenarioError(f"{field}: expected {n} weights (one per {what} of "
                                    f"{type(system).__name__}), got {np.size(v)}")
        if alpha_column not in (None, "taylor", "chapter"):
            raise ScenarioError(f"alpha_column: expected None, 'taylor' or 'chapter', "
                                f"got {alpha_column!r}")
        self.limits, self.settings = limits, settings
        self.Te = float(settings.Te)
        self.N = int(settings.horizon)
        self.h_nominal = np.asarray(settings.stage_dts, float)
        self.span = float(self.h_nominal.sum())
        self.Q = np.asarray(settings.Q, float)
        self.R = np.asarray(settings.R, float)
        self.angle_states = tuple(system.angle_states)
        self.path_frame = settings.Q_frame == "path"
        if self.path_frame and not is_builtin_uav(system):
            raise ScenarioError(f"controller.Q_frame = 'path': needs the built-in UAV model "
                                f"(position and heading states), got {type(system).__name__}")
        self.alpha_column = alpha_column
        self.n_qp_inputs = self.n_u + (alpha_column is not None)
        lo, hi = settings.alpha_bounds
        self.alpha_bounds = (float(lo), float(hi))
        if alpha_column is not None and not settings.alpha_weight > 0:
            raise ScenarioError(f"controller.alpha_weight: the speed-linear mode needs a "
                                f"weight > 0 on (α − 1)², got {settings.alpha_weight!r}")
        self.osqp_settings = osqp_settings

    def stage_dts(self, n: int) -> np.ndarray:
        """Steps of an ``n``-stage horizon: the nominal ones, extended by the last."""
        h = self.h_nominal
        if n <= h.size:
            return h[:n].copy()
        return np.concatenate([h, np.full(n - h.size, h[-1])])

    def input_limits(self, n: int, bank: float | None = None, bank_rate: float | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(u_min, u_max, du_first, du_stage)`` of the QP of ``n`` stages (rate limit
        ``rate · Te`` on the first move and ``rate · dt`` between stages), with the bank
        box and rate replaced when given (the QP's bank coordinates,
        :class:`~flatmpc.control.mpc.turn_gain.TurnGain`); α's entries appended for an α input."""
        lim = self.limits
        h = self.stage_dts(n)
        rate = np.array(lim.du_max, float)
        u_min, u_max = np.array(lim.u_min, float), np.array(lim.u_max, float)
        if bank is not None:
            u_min[1], u_max[1] = -bank, bank
        if bank_rate is not None:
            rate[1] = bank_rate
        du_first = rate * self.Te
        du_stage = rate * h[:-1, None]
        if self.alpha_column is not None:
            lo, hi = self.alpha_bounds
            u_min, u_max = np.append(u_min, lo), np.append(u_max, hi)
            du_first = np.append(du_first, np.inf)
            du_stage = np.column_stack([du_stage, np.full(n - 1, np.inf)])
        return u_min, u_max, du_first, du_stage

    def qp(self, n: int) -> LinearMPC:
        """The QP of ``n`` stages (limits :meth:`input_limits`; rate weight
        ``rate_weight / dt``)."""
        s = self.settings
        h = self.stage_dts(n)
        rw = np.asarray(s.rate_weight, float)
        hp = h[:-1, None]                                  # time between u_{k−1} and u_k
        R = self.R
        u_min, u_max, du_first, du_stage = self.input_limits(n)
        du_w = rw / hp
        du_w1 = rw / self.Te
        if self.alpha_column is not None:
            R = np.append(R, float(s.alpha_weight))
            du_w = np.column_stack([du_w, np.zeros(n - 1)])
            du_w1 = np.append(du_w1, 0.0)
        return LinearMPC(self.n_x, self.n_qp_inputs, n, self.Q, R, u_min, u_max,
                         P=None if s.terminal == "riccati" else np.zeros((self.n_x, self.n_x)),
                         du_first=du_first, du_stage=du_stage if n > 1 else None,
                         du_weight=du_w if n > 1 else None, du_weight_first=du_w1,
                         angle_states=self.angle_states, steps_per_stage=h / self.Te,
                         rate_penalty=s.rate_penalty,
                         coupled_states=((0, 1),) if self.path_frame else (),
                         osqp_settings=self.osqp_settings, qp_solver=s.qp_solver)


class Models:
    """Linearization tables, reference sampler and wind-feasible timing of a controller.

    Parameters
    ----------
    trajectory : Trajectory
    problem : Problem
    wind_tol : float
        The tables (and the timing) are rebuilt along the wind-aware reference when the
        wind used for the reference moves more than this from theirs [m/s].

    Attributes
    ----------
    tables : dict of float → LinearizationTable
        One table per distinct stage step.
    table : LinearizationTable
        The table of the first stage's step (its cells are every table's cells).
    sampler : ReferenceSampler
    timing : WindTiming or None
        ``None`` unless ``settings.timing = "wind-feasible"`` with a wind-aware reference.
    rebuilds : int
        Rebuilds for a new wind since construction (a version number of the models).
    """

    def __init__(self, trajectory: Trajectory, problem: Problem, wind_tol: float = 0.2) -> None:
        s = problem.settings
        if not np.isfinite(wind_tol) or wind_tol < 0:
            raise ScenarioError(f"wind_tol: expected a finite number >= 0 m/s, got {wind_tol!r}")
        self.wind_tol = float(wind_tol)
        self.trajectory = trajectory
        self.settings = s
        h = problem.h_nominal
        self.tables = {dt: LinearizationTable(trajectory, s.n_lin, dt, s.discretization)
                       for dt in sorted(set(h.tolist()))}
        self.table = self.tables[float(h[0])]
        self.sampler: ReferenceSampler = controller_sampler(trajectory, s)
        self.timing = (WindTiming(self.sampler, problem.limits)
                       if s.timing == "wind-feasible" and s.wind_reference else None)
        self.rebuilds = 0
        self._Q, self._R = problem.Q, problem.R
        self._path_frame = problem.path_frame
        self._Qs: np.ndarray | None = None
        self._Qs_key = -1
        self._riccati = s.terminal == "riccati"
        self._last_dt = float(h[-1])
        self._warm_terminal()
        self._alpha_column = problem.alpha_column
        self._b2: np.ndarray | None = None
        self._b2_key = -1
        self._tau1 = np.empty(1)

    def update(self, w_ref: np.ndarray) -> bool:
        """Rebuild the tables (and the timing) for the reference wind ``w_ref`` if it
        moved more than ``wind_tol``; returns whether it did."""
        timing = self.timing
        if timing is not None:
            if not _moved(w_ref, timing.wind, self.wind_tol):
                return False
            timing.update(w_ref)
            fl = retime_flags(self.table.flags_nominal, *timing.rate(self.table.times))
            for tab in self.tables.values():
                tab.rebuild(w_ref, fl)
        else:
            if not _moved(w_ref, self.table.wind, self.wind_tol):
                return False
            for tab in self.tables.values():
                tab.rebuild(w_ref)
        self.rebuilds += 1
        self._warm_terminal()
        return True

    def _warm_terminal(self) -> None:
        """The Riccati terminal weights of every cell of the last stage's table, at once
        (:meth:`~flatmpc.control.mpc.linearization.LinearizationTable.terminal_costs`), at construction
        and after each rebuild: all cells at once cost a few times one cell alone, so no
        step that changes cells pays a Riccati solve. The table keeps them until its next
        rebuild."""
        if self._riccati:
            self.terminal_weight(self._last_dt, 0)

    def terminal_weight(self, dt: float, cell: int) -> np.ndarray:
        """The Riccati terminal weight ``P_j`` of cell ``j`` of the table of step ``dt``
        (every cell of that table computed on first use after a rebuild)."""
        Q = self.stage_weights() if self._path_frame else self._Q
        return self.tables[dt].terminal_costs(Q, self._R)[cell]

    def stage_weights(self) -> np.ndarray:
        """The stage weight of every cell, ``(N_l, n_x, n_x)``: ``diag(Q)`` with the
        position block ``Rᵀ diag(Q[0], Q[1]) R`` in the frame of the cell's reference
        ground track (``Q_frame = "path"``; its ground velocity ``v_a (cos Ψ, sin Ψ) + w``
        at the tables' wind), recomputed after a rebuild."""
        if self._Qs is None or self._Qs_key != self.rebuilds:
            tab = self.table
            nl, nx = tab.x.shape
            Qs = np.zeros((nl, nx, nx))
            Qs[:, np.arange(nx), np.arange(nx)] = self._Q
            psi, va = tab.x[:, 2], tab.u[:, 0]
            vg = np.column_stack([va * np.cos(psi), va * np.sin(psi)]) + tab.wind
            t = vg / np.linalg.norm(vg, axis=1, keepdims=True)
            qa, qc = float(self._Q[0]), float(self._Q[1])
            Qs[:, 0, 0] = qa * t[:, 0] ** 2 + qc * t[:, 1] ** 2
            Qs[:, 1, 1] = qa * t[:, 1] ** 2 + qc * t[:, 0] ** 2
            Qs[:, 0, 1] = Qs[:, 1, 0] = (qa - qc) * t[:, 0] * t[:, 1]
            self._Qs, self._Qs_key = Qs, self.rebuilds
        return self._Qs

    def rate(self, tau: float) -> float:
        """``dτ/dt`` of the reference at ``τ`` (σ of the wind-feasible timing, else 1)."""
        if self.timing is None:
            return 1.0
        self._tau1[0] = tau
        return float(self.timing.rate(self._tau1)[0][0])

    def reference(self, tau: float, offsets: np.ndarray, alpha: float,
                  w_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Reference at ``τ + α t_s`` (``t_s = offsets``), flown at ``α σ`` (the same path):
        ``(x_ref (m, n_x), u_ref (m, n_u))``."""
        timing = self.timing
        if timing is not None:
            taus = timing.advance(tau, alpha * offsets) if alpha != 1.0 \
                else timing.advance(tau, offsets)
            taus[0] = tau
            sg, sl = timing.rate(taus)
            if alpha != 1.0:
                sg = alpha * sg
                sl = alpha * sl
            return self.sampler.reference(taus, w_ref, sg, sl)
        taus = tau + alpha * offsets
        if alpha == 1.0:
            return self.sampler.reference(taus, w_ref)
        return self.sampler.reference(taus, w_ref, np.full(taus.size, alpha), None)

    def references(self, tau: float, offsets: np.ndarray, alphas: np.ndarray,
                   w_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`reference` for several α in one vectorised pass:
        ``(m, n + 1, n_x)``, ``(m, n + 1, n_u)``."""
        a = np.asarray(alphas, float)
        n1 = offsets.size
        off = (a[:, None] * offsets[None, :]).ravel()
        rep = np.repeat(a, n1)
        timing = self.timing
        if timing is not None:
            taus = timing.advance(tau, off)
            taus[::n1] = tau
            sg, sl = timing.rate(taus)
            x, u = self.sampler.reference(taus, w_ref, rep * sg, rep * sl)
        else:
            x, u = self.sampler.reference(tau + off, w_ref, rep, None)
        return x.reshape(a.size, n1, -1), u.reshape(a.size, n1, -1)

    def alpha_column_unit(self) -> np.ndarray:
        """``B2 / dt`` of (8.29) at every linearization point, at the tables' wind
        (:func:`~flatmpc.control.mpc.varsampling.alpha_linearization`, recomputed after a rebuild)."""
        if self._alpha_column is None:
            raise ScenarioError("alpha_column_unit: this problem has no α input")
        if self._b2_key != self.rebuilds or self._b2 is None:
            tab = self.table
            w = tab.wind if (tab.wind[0] != 0.0 or tab.wind[1] != 0.0) else None
            self._b2 = alpha_linearization(self.trajectory.system, tab.x, tab.u, 1.0,
                                           d=w, form=self._alpha_column).B2
            self._b2_key = self.rebuilds
        return self._b2


class Horizon:
    """One QP of ``n`` stages with its model buffers (built once, reused every step).

    Parameters
    ----------
    problem : Problem
    models : Models
    n : int
        Number of stages (steps ``problem.stage_dts(n)``).

    Attributes
    ----------
    mpc : LinearMPC
    h : ndarray (n,)
        Step of every stage [s].
    offsets : ndarray (n + 1,)
        Times of the stages from the current one, ``[0, cumsum(h)]`` [s].
    cells : ndarray (n,) of int or None
        Voronoi cells of the stages at the last selection.
    A, B : ndarray
        The stages' models ``(n, n_x, n_x)``, ``(n, n_x, n_qp_inputs)``.
    P : ndarray (n_x, n_x) or None
        Terminal weight (the DARE solution of the last stage's cell) when ``terminal =
        "riccati"``.
    Q_stage : ndarray (n_x, n_x) or None
        Stage weight of the selected cell (:meth:`Models.stage_weights`) when
        ``Q_frame = "path"``.
    """

    def __init__(self, problem: Problem, models: Models, n: int) -> None:
        self.problem, self.models, self.n = problem, models, int(n)
        self.h = h = problem.stage_dts(n)
        for dt in np.unique(h):
            if float(dt) not in models.tables:          # pragma: no cover - extension uses h[-1]
                raise ScenarioError(f"horizon: no linearization table for the step {dt} s")
        self.mpc = problem.qp(n)
        self.offsets = np.concatenate([[0.0], np.cumsum(h)])
        self.groups = [(float(dt), np.flatnonzero(h == dt)) for dt in np.unique(h)]
        nx, nu = problem.n_x, problem.n_u
        self.A = np.empty((n, nx, nx))
        self.B = np.zeros((n, nx, problem.n_qp_inputs))
        self._fx = np.empty((n, nx))              # Voronoi features of the stages
        self._fu = np.empty((n, nu))
        self.cells: np.ndarray | None = None
        self.P: np.ndarray | None = None
        self.Q_stage: np.ndarray | None = None
        self._path_frame = problem.path_frame
        self._key: int | None = None              # models.rebuilds the buffers are from
        s = problem.settings
        self._time_varying = s.model == "time-varying" and n > 1
        self._riccati = s.terminal == "riccati"
        self._about_reference = s.affine == "reference"
        self._linear_input = s.reference_input == "linear"
        self._method = s.discretization
        self._uav = is_builtin_uav(problem.system)
        tg = float(s.gust_decay_s)
        self._gust_decay = np.exp(-self.offsets[:-1] / tg)[:, None] if tg > 0 else None
        self._w_stage = np.empty((n, WIND_DIM))

    def reset(self) -> None:
        """Forget the plan, the warm start and the selected cells (start of a run)."""
        self.mpc.reset()
        self.cells = None
        self._key = None

    def model_wind(self, mean: np.ndarray, gust: np.ndarray) -> np.ndarray:
        """The prediction model's wind: ``mean (2,)`` without a gust (or with
        ``gust_decay_s = 0``), else per stage ``(n, 2)``, ``mean + gust e^{−t_k/gust_decay_s}``
        with ``t_k`` the start of stage ``k``."""
        if self._gust_decay is None or not (gust[0] != 0.0 or gust[1] != 0.0):
            return mean
        w = self._w_stage
        np.multiply(self._gust_decay, gust, out=w)
        w += mean
        return w

    def reference(self, tau: float, alpha: float, w_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The stages' reference at ``τ + α t_s`` under ``w_ref`` (:meth:`Models.reference`)."""
        return self.models.reference(tau, self.offsets, alpha, w_ref)

    def select(self, x: np.ndarray, u_prev: np.ndarray, x_ref: np.ndarray,
               u_ref: np.ndarray) -> tuple[bool, np.ndarray | None]:
        """Voronoi cells of the stages (8.15)–(8.17) and their models in :attr:`A`, :attr:`B`.

        The cell of the measured ``(x, u_prev)`` for every stage (``model = "single"``,
        the chapter) or, for stage ``k >= 1``, the cell of its own reference point
        (``"time-varying"``). Returns ``(changed, P)``: whether the matrices changed since
        the last call, and the new terminal weight (``None`` when unchanged).
        """
        m = self.models
        table = m.table
        n = self.n
        key = m.rebuilds
        if self._time_varying:
            cells = table.select_stages(x, u_prev, x_ref, u_ref, self._fx, self._fu)
        else:
            j = table.select_one(x, u_prev, None if self.cells is None else int(self.cells[0]))
            if self.cells is not None and self._key == key and self.cells[0] == j:
                return False, None
            cells = np.full(n, j)
        if self.cells is not None and self._key == key and np.array_equal(cells, self.cells):
            return False, None
        self.cells = cells
        self._key = key
        nu = self.problem.n_u
        for dt, ks in self.groups:
            tab = m.tables[dt]
            self.A[ks] = tab.A[cells[ks]]
            self.B[ks, :, :nu] = tab.B[cells[ks]]
        if self.problem.alpha_column is not None:
            np.multiply(m.alpha_column_unit()[cells], self.h[:, None], out=self.B[:, :, nu])
        if self._path_frame:
            self.Q_stage = m.stage_weights()[int(cells[0])]
        if not self._riccati:
            return True, None
        self.P = m.terminal_weight(float(self.h[-1]), int(cells[-1]))
        return True, self.P

    def f_d(self, x: np.ndarray, u: np.ndarray, w: np.ndarray,
            u_end: np.ndarray | None = None) -> np.ndarray:
        """``f^d`` of every stage with its own step, ``x (..., n, n_x)`` → ``(..., n, n_x)``
        (input ramped to ``u_end`` when given; wind ``w`` (2,) or per stage (n, 2))."""
        sys_ = self.problem.system
        d = w if np.any(w != 0.0) else None
        if self._uav:                           # closed form of the built-in UAV
            return closed_form_step(sys_, x, u, self.h, self._method, d, u_end)  # type: ignore[arg-type]
        out = np.empty(x.shape)
        for dt, ks in self.groups:
            dk = d[ks] if d is not None and d.ndim == 2 else d
            out[..., ks, :] = discretize(sys_, x[..., ks, :], u[..., ks, :], dt, self._method, dk,
                                         None if u_end is None else u_end[..., ks, :])
        return out

    def residual(self, x_ref: np.ndarray, u_ref: np.ndarray, w_mod: np.ndarray) -> np.ndarray:
        """The model's one-step residual along the reference(s),
        ``c_k = f^d(x_k^ref, u_k^ref, w) − x_{k+1}^ref``, ``(..., n, n_x)``; ``x_ref``
        ``(..., n + 1, n_x)``, ``u_ref`` ``(..., n + 1, n_u)`` (the input ramps to the
        next stage's when ``reference_input = "linear"``)."""
        n = self.n
        u_end = u_ref[..., 1:n + 1, :] if self._linear_input else None
        c = self.f_d(x_ref[..., :n, :], u_ref[..., :n, :], w_mod, u_end)
        c -= x_ref[..., 1:n + 1, :]
        return c

    def affine(self, x_ref: np.ndarray, u_ref: np.ndarray, w_mod: np.ndarray) -> np.ndarray:
        """``c`` (expansion about the reference, ``affine = "reference"``) or ``d`` (the
        cells' affine terms (8.14) with the wind terms of (8.35), ``affine = "cell"``)."""
        if self._about_reference:
            return self.residual(x_ref, u_ref, w_mod)
        n, m = self.n, self.models
        cells = self.cells
        dd = np.empty((n, self.problem.n_x))
        for dt, ks in self.groups:
            tab = m.tables[dt]
            ck = cells[ks]                                          # type: ignore[index]
            dw = w_mod - tab.wind
            dw = dw[ks] if dw.ndim == 2 else dw
            dd[ks] = (tab.d[ck] + tab.branch_shift(ck, x_ref[ks])
                      + (tab.E[ck] @ dw[..., None])[..., 0])
        if self.problem.alpha_column is not None:
            # the QP adds B2 · α^j (α^j = 1, the α input's reference) to the cell's model:
            # take it out of d so that α = 1 is the tracking model (8.13)
            dd -= self.B[:, :, self.problem.n_u]
        return dd

    def solve(self, x: np.ndarray, u_prev: np.ndarray, x_ref: np.ndarray, u_ref: np.ndarray,
              w_mod: np.ndarray, u_qp: np.ndarray | None = None, u_prev_qp: np.ndarray | None = None,
              *, select: bool = True, c: np.ndarray | None = None) -> MPCSolution:
        """Cells (if ``select``), affine terms (unless ``c`` is given) and the QP solve.

        Parameters
        ----------
        x : ndarray (n_x,)
            State shown to the QP.
        u_prev : ndarray (n_u,)
            Previous command (cell selection, rate limit).
        x_ref, u_ref : ndarray (n + 1, n_x), (n + 1, n_u)
            The stages' reference.
        w_mod : ndarray (2,) or (n, 2)
            Wind of the prediction model (:meth:`model_wind`).
        u_qp, u_prev_qp : ndarray, optional
            Input reference ``(n, n_qp_inputs)`` and previous input of the QP when it has
            inputs beyond the model's (α); default ``u_ref[:n]`` and ``u_prev``.
        select : bool
            Select the cells (False: keep the models of the last call).
        c : ndarray (n, n_x), optional
            The affine terms, when the caller has them (:meth:`residual`).
        """
        changed, P = self.select(x, u_prev, x_ref, u_ref) if select else (False, None)
        if c is None:
            c = self.affine(x_ref, u_ref, w_mod)
        uq = u_ref[:self.n] if u_qp is None else u_qp
        up = u_prev if u_prev_qp is None else u_prev_qp
        Qs = self.Q_stage if changed else None
        if self._about_reference:
            return self.mpc.solve(x, up, self.A, self.B, None, x_ref, uq, P=P,
                                  model_changed=changed, c=c, check_P=False, Q_stage=Qs)
        return self.mpc.solve(x, up, self.A, self.B, c, x_ref, uq, P=P, model_changed=changed,
                              check_P=False, Q_stage=Qs)
