"""How an MPC step chooses its plan: the plan strategies of the modes.

:class:`FixedSpeed` (``tracking``, ``path``)
    One QP for the reference at ``τ + t_s``.
:class:`SpeedSearch` (``speed``, (8.22))
    The reference of stage s is taken at ``τ_c + α t_s``: the same path flown at α times
    its (wind-feasible) speed — the flags are re-timed with ``α σ``, so the reference
    airspeed and bank match the stretched positions. α ∈ ``controller.alpha_bounds`` is
    chosen each step by a scalar search on the exact cost of (8.22): the QP is solved at
    ``α_prev − h``, ``α_prev`` and ``α_prev + h`` (warm started), the parabola through the
    three optimal costs gives a candidate (kept within ``α_prev ± alpha_trust``), which is
    solved too unless it lies within ``alpha_tol`` of a probe, and the best of the three
    or four is applied (the search's resolution is ``alpha_tol``; the cost is flat in α
    near its minimum). The cost compared is the QP's own objective
    (:meth:`~flatmpc.control.mpc.qp.LinearMPC.objective`: state, terminal, input and input-rate
    terms) plus ``N · alpha_weight · (α − 1)²`` — (8.33)'s ``Σ_s ‖α(k+s) − 1‖`` for one α
    per horizon.

    With ``PathSettings(alpha_search="gradient")`` a step solves one QP, at the α chosen
    by the previous step, and moves α for the next by a Newton step: the gradient
    ``dJ*/dα`` comes from that QP's primal and dual solution by the envelope theorem
    (:meth:`~flatmpc.control.mpc.qp.LinearMPC.cost_gradient`; no second solve), the curvature
    from one more QP at ``α + alpha_step`` every ``alpha_curvature_s`` (bounded below by
    the α term's ``2 N alpha_weight``), the step bounded by ``alpha_trust`` (and taken
    only when it is longer than ``alpha_deadband``): one QP on all but 1 in 200 steps, a
    real-time iteration on α. ``J(α)`` is a narrow valley (its curvature, ~1e10, is the
    input weight on a reference airspeed that moves with α) whose floor drifts with the
    airspeed command. An α that follows every drift flew calm air with moderate
    turbulence twice as badly as the probes, whose α holds still until the vertex is
    ``alpha_tol`` away; a dead band of the same 0.01 flies closer to them, but its jumps
    of α cost QP iterations.
:class:`SpeedInput` (``speed-linear``, (8.23)–(8.34))
    α becomes a QP input per stage, ``α_s``, through the variable-sampling model (its
    column is built by :class:`~flatmpc.control.mpc.horizon.Horizon`; see :mod:`flatmpc.control.mpc.modes`).

Adaptive horizon (Remark 8.8, ``controller.adaptive_horizon``)
    For the α strategies the horizon of the next QP is
    :func:`~flatmpc.control.mpc.varsampling.adaptive_horizon` of the α of the last solution (the
    Remark's well-posed reading: the smallest n with ``Σ_{s<n} α_s dt_s ≥ Σ_{s<N_p} dt_s``;
    stages past ``N_p`` take the last step): in ``speed-linear`` that keeps the time the
    prediction spans at its nominal value; in ``speed`` it keeps the virtual-time span
    of the reference, ``n α dt``, at ``N_p dt``. One QP is set up per horizon length, on
    first use.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from flatmpc.errors import ScenarioError
from flatmpc.control.mpc.varsampling import adaptive_horizon
from flatmpc.control.mpc.horizon import Horizon, Problem
from flatmpc.control.mpc.qp import SOLVED_STATUSES, MPCSolution

__all__ = ["FixedSpeed", "PlanResult", "PlanStrategy", "SpeedInput", "SpeedSearch"]


class PlanResult(NamedTuple):
    """The plan of one step."""

    solution: MPCSolution
    x_ref: np.ndarray
    u_ref: np.ndarray
    alpha: float


class PlanStrategy:
    """Chooses the plan of a step from one or more QP solves (base: α fixed at 1).

    Parameters
    ----------
    problem : Problem
    path : PathSettings
        The α search's settings and the adaptive horizon's rule.
    """

    #: The QP has α as an extra input (the problem's ``alpha_column``).
    alpha_input = False
    #: Whether α varies (then the horizon may adapt, Remark 8.8).
    uses_alpha = False

    def __init__(self, problem: Problem, path: Any) -> None:
        self.problem = problem
        self.path = path
        N = problem.N
        lo, hi = problem.alpha_bounds
        if problem.settings.adaptive_horizon and self.uses_alpha:
            self.n_min = max(1, math.floor(N / hi + 1e-9))
            self.n_max = max(N, math.ceil(N / lo - 1e-9))
        else:
            self.n_min = self.n_max = N
        self.alpha = 1.0

    def reset(self) -> None:
        """Start a run (α = 1)."""
        self.alpha = 1.0

    @property
    def lead_alpha(self) -> float:
        """The speed factor of the virtual time over the controller's lead
        (:meth:`~flatmpc.control.mpc.controller.MPCController._lead`): that of the reference the
        plans follow, the applied α where α stretches the reference's timing (``speed``)."""
        return self.alpha

    def next_horizon(self) -> int:
        """Stages of the next QP."""
        return self.problem.N

    def _adapted(self, alpha: np.ndarray) -> int:
        """Remark 8.8: horizon covering the nominal span with stage steps ``α_s dt_s``."""
        p = self.problem
        hh = p.stage_dts(self.n_max)
        mean_h = p.span / p.N
        return adaptive_horizon(alpha[: self.n_max] * hh / mean_h, p.N, n_max=self.n_max,
                                n_min=self.n_min, rule=self.path.horizon_rule)

    def plan(self, hz: Horizon, x: np.ndarray, u_prev: np.ndarray, tau: float,
             w_ref: np.ndarray, w_mod: np.ndarray) -> PlanResult:
        """The plan for the state ``x`` shown to the QP at virtual time ``tau``."""
        x_ref, u_ref = hz.reference(tau, 1.0, w_ref)
        sol = hz.solve(x, u_prev, x_ref, u_ref, w_mod)
        return PlanResult(sol, x_ref, u_ref, 1.0)


class FixedSpeed(PlanStrategy):
    """α = 1: one QP per step (``tracking``, ``path``)."""


class SpeedSearch(PlanStrategy):
    """The ``speed`` mode's scalar search on α (module notes).

    Attributes
    ----------
    evaluations : int
        QP solves of the last step.
    cost : float
        Cost of (8.22) (plus the α term) of the applied plan.
    gradient, curvature : float
        Gradient search: ``dJ/dα`` at the last step's α and the last measured curvature
        (NaN before the first step, and for the probes).
    """

    uses_alpha = True

    #: Step of the forward differences of the reference in α (gradient search).
    EPS = 1e-4

    def __init__(self, problem: Problem, path: Any) -> None:
        super().__init__(problem, path)
        self.evaluations = 0
        self._cost: float | None = math.nan
        self._cost_of: tuple[Any, ...] = ()
        self._last: tuple[Any, ...] | None = None
        self._every = max(1, round(path.alpha_curvature_s / problem.Te))
        self.reset()

    def reset(self) -> None:
        super().reset()
        self._a_next = 1.0                  # the α of the next QP (gradient search)
        self._since_curv = 0
        self.curvature = math.nan
        self.gradient = math.nan

    def next_horizon(self) -> int:
        if not self.problem.settings.adaptive_horizon:
            return self.problem.N
        a = self._a_next if self.path.alpha_search == "gradient" else self.alpha
        return self._adapted(np.full(self.n_max, a))

    def _cost_fn(self, hz: Horizon, sol: MPCSolution, x_ref: np.ndarray, u_ref: np.ndarray,
              u_prev: np.ndarray, alpha: float) -> float:
        w_a = float(self.problem.settings.alpha_weight)
        return hz.mpc.objective(sol, x_ref, u_ref[:hz.n], u_prev) + hz.n * w_a * (alpha - 1.0) ** 2

    @property
    def cost(self) -> float:
        """Cost of (8.22) (plus the α term) of the applied plan (computed when asked in
        the gradient search, which does not need it)."""
        if self._cost is None:
            hz, r, u_prev = self._cost_of
            self._cost = self._cost_fn(hz, r.solution, r.x_ref, r.u_ref, u_prev, r.alpha)
        return self._cost

    @cost.setter
    def cost(self, value: float) -> None:
        self._cost = value

    def _evaluate(self, hz: Horizon, x: np.ndarray, u_prev: np.ndarray, tau: float, alpha: float,
                  w_ref: np.ndarray, w_mod: np.ndarray,
                  given: tuple[np.ndarray, np.ndarray, np.ndarray | None] | None = None,
                  cost: bool = True) -> tuple[float, PlanResult]:
        """QP at one α (the cells are selected at the first evaluation of a step);
        ``given`` = that α's reference and residual (vectorised probes); without ``cost``
        a solved QP's cost is returned as 0."""
        if given is None:
            x_ref, u_ref = hz.reference(tau, alpha, w_ref)
            c = None
        else:
            x_ref, u_ref, c = given
        sol = hz.solve(x, u_prev, x_ref, u_ref, w_mod, select=self.evaluations == 0, c=c)
        self.evaluations += 1
        res = PlanResult(sol, x_ref, u_ref, alpha)
        if sol.status not in SOLVED_STATUSES:
            return math.inf, res
        if not cost:
            return 0.0, res
        return self._cost_fn(hz, sol, x_ref, u_ref, u_prev, alpha), res

    def cost_at(self, alpha: float) -> float:
        """Cost of (8.22) (plus the α term) at ``alpha`` for the state, virtual time and
        wind of the last step — one QP solve, for analysis (``J(α)`` curves, tests); it
        moves the solver's warm start but not the controller's state."""
        if self._last is None:
            raise ScenarioError("cost_at: no step taken yet (call step first)")
        a = float(alpha)
        if not math.isfinite(a) or a <= 0:
            raise ScenarioError(f"alpha: expected a finite number > 0, got {alpha!r}")
        hz, x, u_prev, tau, w_ref, w_mod = self._last
        n_eval = self.evaluations
        self.evaluations = 1                       # keep the cells of that step
        try:
            return self._evaluate(hz, x, u_prev, tau, a, w_ref, w_mod)[0]
        finally:
            self.evaluations = n_eval

    def _gradient(self, hz: Horizon, r: PlanResult, x: np.ndarray, u_prev: np.ndarray,
                  xs: np.ndarray, us: np.ndarray, cs: np.ndarray | None, j: int,
                  w_mod: np.ndarray) -> float:
        """``dJ/dα`` of the solve just made, with the reference at its α + EPS at ``j``
        of ``xs, us`` (:meth:`~flatmpc.control.mpc.qp.LinearMPC.cost_gradient`)."""
        if cs is not None:
            side = (xs[j], us[j], None, cs[j])
        else:
            side = (xs[j], us[j], hz.affine(xs[j], us[j], w_mod), None)
        g = hz.mpc.cost_gradient(r.solution, x, u_prev, r.u_ref, side, self.EPS)
        return g + 2.0 * hz.n * float(self.problem.settings.alpha_weight) * (r.alpha - 1.0)

    def _plan_gradient(self, hz: Horizon, x: np.ndarray, u_prev: np.ndarray, tau: float,
                       w_ref: np.ndarray, w_mod: np.ndarray) -> PlanResult:
        """One QP at the step's α, then a Newton step on α for the next (module notes)."""
        lo, hi = self.problem.alpha_bounds
        p = self.path
        a = min(max(self._a_next, lo), hi)
        e = self.EPS
        probe = self._since_curv <= 0 or not math.isfinite(self.curvature)
        h = min(p.alpha_step, 0.5 * (hi - lo))
        a2 = a + h if a + h <= hi else a - h
        alphas = [a, a + e] + ([a2, a2 + e] if probe else [])
        xs, us = hz.models.references(tau, hz.offsets, np.array(alphas), w_ref)
        cs = hz.residual(xs, us, w_mod) if hz.problem.settings.affine == "reference" else None
        J, r = self._evaluate(hz, x, u_prev, tau, a, w_ref, w_mod,
                              (xs[0], us[0], None if cs is None else cs[0]), cost=False)
        if not math.isfinite(J):          # a failed solve: keep α
            self.cost = J
            self._a_next = a
            self.gradient = math.nan
            return r
        self._cost, self._cost_of = None, (hz, r, self._last[2])
        g = self._gradient(hz, r, x, u_prev, xs, us, cs, 1, w_mod)
        self.gradient = g
        if probe:
            start = hz.mpc.iterate()
            J2, r2 = self._evaluate(hz, x, u_prev, tau, a2, w_ref, w_mod,
                                    (xs[2], us[2], None if cs is None else cs[2]), cost=False)
            if math.isfinite(J2):
                g2 = self._gradient(hz, r2, x, u_prev, xs, us, cs, 3, w_mod)
                self.curvature = (g2 - g) / (a2 - a)
            hz.mpc.warm_start(*start)      # the next step starts from the applied plan,
            hz.mpc.adopt_plan(r.solution)  # and a failed one shifts it
            self._since_curv = self._every
        self._since_curv -= 1
        # Newton step; the α term's own curvature bounds the model's below
        floor = max(2.0 * hz.n * float(self.problem.settings.alpha_weight), 1e-9)
        H = self.curvature if math.isfinite(self.curvature) and self.curvature > floor else floor
        step = -g / H
        if abs(step) > p.alpha_deadband:
            step = min(max(step, -p.alpha_trust), p.alpha_trust)
            self._a_next = min(max(a + step, lo), hi)
        else:
            self._a_next = a
        return r

    def plan(self, hz: Horizon, x: np.ndarray, u_prev: np.ndarray, tau: float,
             w_ref: np.ndarray, w_mod: np.ndarray) -> PlanResult:
        lo, hi = self.problem.alpha_bounds
        a0 = min(max(self.alpha, lo), hi)
        self.evaluations = 0
        self._last = (hz, x.copy(), u_prev.copy(), tau, w_ref.copy(), w_mod.copy())
        if hi - lo < 1e-12:
            J, best = self._evaluate(hz, x, u_prev, tau, a0, w_ref, w_mod)
            self.cost = J
            return best
        if self.path.alpha_search == "gradient":
            return self._plan_gradient(hz, x, u_prev, tau, w_ref, w_mod)
        p = self.path
        h = min(p.alpha_step, 0.5 * (hi - lo))
        c = min(max(a0, lo + h), hi - h)               # probes inside the bounds
        probes = (c, c - h, c + h)                     # c first: warm start from the last step
        xs, us = hz.models.references(tau, hz.offsets, np.array(probes), w_ref)
        cs = hz.residual(xs, us, w_mod) if hz.problem.settings.affine == "reference" else None
        def probe(i: int) -> tuple[float, PlanResult]:
            return self._evaluate(hz, x, u_prev, tau, probes[i], w_ref, w_mod,
                                  (xs[i], us[i], None if cs is None else cs[i]))

        J, r = probe(0)
        # OSQP's iterate after c: the other probes start from it (not each from the
        # previous probe's), and a failed solve's iterate is not kept
        start = hz.mpc.iterate() if math.isfinite(J) else hz.mpc.cold_start()
        tried: list[tuple[float, float, PlanResult]] = [(J, c, r)]
        starts = [start]                               # the iterate after each probe
        for i in (1, 2):
            hz.mpc.warm_start(*start)
            J, r = probe(i)
            tried.append((J, probes[i], r))
            starts.append(hz.mpc.iterate())
        J0, Jm, Jp = tried[0][0], tried[1][0], tried[2][0]
        curv = Jm - 2.0 * J0 + Jp
        trust = p.alpha_trust
        if math.isfinite(curv) and curv > 0.0:
            a_new = c - 0.5 * h * (Jp - Jm) / curv     # vertex of the parabola
        else:                                          # concave or a failed probe: go downhill
            a_new = c - trust if Jm < Jp else c + trust
        a_new = min(max(a_new, a0 - trust, lo), a0 + trust, hi)
        if min(abs(a_new - a) for _, a, _ in tried) > p.alpha_tol:
            hz.mpc.warm_start(*start)
            J, r = self._evaluate(hz, x, u_prev, tau, a_new, w_ref, w_mod)
            tried.append((J, a_new, r))
            starts.append(hz.mpc.iterate())
        i_best = min(range(len(tried)), key=lambda i: tried[i][0])
        if math.isfinite(tried[i_best][0]):
            hz.mpc.warm_start(*starts[i_best])         # the next step starts from the plan,
            hz.mpc.adopt_plan(tried[i_best][2].solution)   # and a failed one shifts it
        J, _, best = tried[i_best]
        self.cost = J
        return best


class SpeedInput(PlanStrategy):
    """The ``speed-linear`` mode: α as a QP input per stage (variable sampling).

    The reference is sampled on the nominal virtual-time grid; the first stage's α
    advances the clock by (8.34).

    Attributes
    ----------
    alpha_plan : ndarray (n_max,)
        The α of every stage of the last plan (extended by its last).
    """

    alpha_input = True
    uses_alpha = True

    def __init__(self, problem: Problem, path: Any) -> None:
        super().__init__(problem, path)
        self.alpha_plan = np.ones(self.n_max)
        self._u_qp: dict[int, np.ndarray] = {}
        self._u_prev_qp = np.empty(problem.n_qp_inputs)

    def reset(self) -> None:
        super().reset()
        self.alpha_plan[:] = 1.0

    def next_horizon(self) -> int:
        if not self.problem.settings.adaptive_horizon:
            return self.problem.N
        return self._adapted(self.alpha_plan)

    @property
    def lead_alpha(self) -> float:
        """1: the reference is sampled on the nominal grid, and α, which only stretches
        the vehicle's step in the prediction, moves no real time."""
        # The applied α here made a loop at the step rate (a large α put the reference far
        # ahead, which asked for a small α, and back): α jumped between its bounds.
        return 1.0

    def plan(self, hz: Horizon, x: np.ndarray, u_prev: np.ndarray, tau: float,
             w_ref: np.ndarray, w_mod: np.ndarray) -> PlanResult:
        x_ref, u_ref = hz.reference(tau, 1.0, w_ref)
        n, nu = hz.n, self.problem.n_u
        uq = self._u_qp.get(n)
        if uq is None:
            uq = self._u_qp[n] = np.ones((n, nu + 1))
        uq[:, :nu] = u_ref[:n]
        up = self._u_prev_qp
        up[:nu] = u_prev
        up[nu] = self.alpha
        sol = hz.solve(x, u_prev, x_ref, u_ref, w_mod, uq, up)
        a = sol.u[:, nu]
        m = min(a.size, self.alpha_plan.size)
        self.alpha_plan[:m] = a[:m]
        self.alpha_plan[m:] = a[-1]
        return PlanResult(sol, x_ref, u_ref, float(a[0]))
