"""The one MPC controller: wind → clock → horizon → plan → record.

Every MPC mode (``tracking``, ``path``, ``speed``, ``speed-linear``; :mod:`flatmpc.control.mpc.modes`)
is this controller with a clock (:mod:`flatmpc.control.mpc.clock`) and a plan strategy
(:mod:`flatmpc.control.mpc.plans`). One step:

1. **wind**: the estimate of :class:`~flatmpc.control.wind_estimator.WindEstimator` (or the known
   wind): the mean wind drives the wind-aware reference, its timing and the models
   (rebuilt when it moved, :meth:`~flatmpc.control.mpc.horizon.Models.update`); the prediction
   model flies the mean plus the current gust, decaying over the horizon
   (:meth:`~flatmpc.control.mpc.horizon.Horizon.model_wind`);
2. **turn gain**: the vehicle's turn-rate gain (:class:`~flatmpc.control.mpc.turn_gain.TurnGain`),
   which maps the QP's bank to the command;
3. **clock**: the virtual time τ of the step (nominal, or re-timed by (8.20)); with a
   lead (the response delay ``settings.response_delay_s`` plus the gust lag
   ``settings.gust_lag_s``) the QP plans from the state predicted that far ahead, against
   the reference as far ahead;
4. **horizon**: the QP of the next horizon length (Remark 8.8 for the α modes);
5. **plan**: one or more QP solves (:meth:`~flatmpc.control.mpc.plans.PlanStrategy.plan`);
6. **record**: the command ``u_0``, :attr:`MPCController.info` and the per-step record.
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Any, Callable

import numpy as np

from flatmpc.control.base import Controller, StepInfo
from flatmpc.errors import IdentificationWarning, ScenarioError
from flatmpc.settings.limits import Limits
from flatmpc.control.mpc.discretize import WIND_DIM
from flatmpc.settings.controller import ControllerSettings
from flatmpc.planning.trajectory import Trajectory
from flatmpc.settings.wind import Wind
from flatmpc.control.wind_estimator import MIN_GUST_TIME_CONSTANT, WindEstimator
from flatmpc.control.mpc.clock import Clock
from flatmpc.control.mpc.horizon import Horizon, Models, Problem
from flatmpc.control.mpc.plans import PlanStrategy
from flatmpc.control.mpc.qp import LinearMPC, MPCSolution
from flatmpc.control.mpc.settings import PathSettings
from flatmpc.control.mpc.turn_gain import TurnGain

__all__ = ["MPCController"]

#: Builds the clock of a controller from its models (``clock(controller) -> Clock``).
ClockFactory = Callable[["MPCController"], Clock]


class MPCController(Controller):
    """An MPC controller of the 3-DOF UAV along a flat reference: a clock and a plan strategy
    on one shared :class:`~flatmpc.control.mpc.horizon.Problem`, models and horizons.

    Parameters
    ----------
    trajectory : Trajectory
        Reference (the 3-state, 2-input UAV flat system).
    limits : Limits, optional
        Input boxes and rate limits.
    settings : ControllerSettings, optional
        Tuning (Te, horizon, stage steps, Q, R, terminal, wind model and reference, timing,
        cells, discretization, re-timing thresholds, α bounds and weight).
    path : PathSettings, optional
        Re-timing window, capture schedule and the α search.
    clock : callable, optional
        ``clock(controller) -> Clock``, called once the models exist; default the
        class's :attr:`make_clock`.
    plan : type, optional
        A :class:`~flatmpc.control.mpc.plans.PlanStrategy` subclass; default the class's
        :attr:`plan_strategy`.
    wind : Wind, optional
        The wind, when known (e.g. in simulation); default: estimated by a
        :class:`~flatmpc.control.wind_estimator.WindEstimator` from the measurements.
    wind_filter_s : float, optional
        Time constant of the wind estimator [s]; default ``settings.wind_filter_s``.
    wind_tol : float, optional
        Wind change that rebuilds the linearization tables [m/s]; default
        ``settings.wind_tol``.
    osqp_settings : dict, optional
        Overrides of :data:`~flatmpc.control.mpc.qp.DEFAULT_OSQP`.

    Attributes
    ----------
    problem : Problem
    models : Models
    clock : Clock
    strategy : PlanStrategy
    turn : TurnGain
        The vehicle's turn-rate gain and the bank map (``settings.turn_gain``).
    response_delay : float
        The compensated delay of the vehicle's turn [s] (``settings.response_delay_s``;
        0, with a warning, when it is left ``"identify"``).
    gust_lag : float
        The lag of the vehicle's drift behind a side gust [s] (``settings.gust_lag_s``;
        0, with a warning, when it is left ``"identify"``).
    lead : float
        ``response_delay + gust_lag``: the QP plans from the state this far ahead.
    wind_estimate : ndarray (2,)
        Wind used at the last step.
    last_solution : MPCSolution or None
    last_reference : (ndarray (n + 1, 3), ndarray (n + 1, 2)) or None
        The reference of the last step over the horizon (wind-aware, re-timed).
    info : StepInfo
        ``tau``, ``tau_c`` (``nan`` unless the step re-timed), ``alpha``, ``cell``,
        ``solve_s`` (wall time of the whole step: wind, clock, references, models and
        every QP solve), ``status``, ``horizon`` (stages of the QP).
    record : dict of str → ndarray
        Per-step values the simulator stores as extras: ``wind_estimate (2,)``, the
        reference actually used, ``x_ref_used (3,)`` and ``u_ref_used (2,)``
        (wind-aware, re-timed), ``turn_gain`` (the applied :attr:`turn` gain), and the
        clock's (``path_distance_m`` when re-timed).
    """

    name = "mpc"
    #: The mode's clock, ``make_clock(controller) -> Clock`` (set by each mode).
    make_clock: ClockFactory | None = None
    #: The mode's plan strategy (set by each mode).
    plan_strategy: type[PlanStrategy] | None = None

    def __init__(self, trajectory: Trajectory, limits: Limits | None = None,
                 settings: ControllerSettings | None = None, path: PathSettings | None = None,
                 *, clock: ClockFactory | None = None, plan: type[PlanStrategy] | None = None,
                 wind: Wind | None = None,
                 wind_filter_s: float | None = None, wind_tol: float | None = None,
                 osqp_settings: dict[str, Any] | None = None) -> None:
        self.trajectory = trajectory
        self.limits = limits = Limits() if limits is None else limits
        self.settings = s = ControllerSettings() if settings is None else settings
        self.path = p = PathSettings() if path is None else path
        if not isinstance(p, PathSettings):
            raise ScenarioError(f"path: expected a PathSettings, got {type(p).__name__}")
        clock = clock if clock is not None else type(self).make_clock
        plan = plan if plan is not None else type(self).plan_strategy
        if clock is None or plan is None:
            raise ScenarioError(f"{type(self).__name__}: give a clock and a plan strategy "
                                f"(or use a mode: TrackingMPC, PathMPC, SpeedMPC, SpeedLinearMPC)")
        sys_ = trajectory.system
        if (sys_.n_x, sys_.n_u) != (3, 2):
            raise ScenarioError(f"trajectory.system: the MPC modes need the 3-state, 2-input UAV "
                                f"model, got n_x={sys_.n_x}, n_u={sys_.n_u}")
        osqp = {"check_termination": int(s.osqp_check_termination),
                "max_iter": int(s.osqp_max_iter), **(osqp_settings or {})}
        self.problem = Problem(sys_, limits, s, alpha_column=p.b2_form if plan.alpha_input else None,
                               osqp_settings=osqp)
        self.models = Models(trajectory, self.problem, s.wind_tol if wind_tol is None else wind_tol)
        self.Te = self.problem.Te
        self.N = self.problem.N
        self.strategy = plan(self.problem, p)
        self.horizons: dict[int, Horizon] = {self.N: Horizon(self.problem, self.models, self.N)}
        self.clock: Clock = clock(self)
        self._known_wind = None if wind is None else wind.vector
        unresolved = [k for k in ("turn_gain", "response_delay_s", "gust_lag_s")
                      if getattr(s, k) == "identify"]
        if unresolved:
            warnings.warn(
                f"controller.{', '.join(unresolved)} = 'identify' but no plant was identified: "
                f"this {self.name} controller flies gain 1, delay 0 and lag 0 (the chapter's "
                f"model). Build it with flatmpc.make_controller(mode, scenario, trajectory, "
                f"plant=...) or give numbers", IdentificationWarning, stacklevel=3)
        gf = s.gust_filter_s     # "auto" is designed by make_controller; unresolved: no noise
        self._estimator = WindEstimator(s.wind_filter_s if wind_filter_s is None else wind_filter_s,
                                        MIN_GUST_TIME_CONSTANT if gf == "auto" else float(gf))
        self._zero_w = np.zeros(WIND_DIM)
        tg = s.turn_gain
        self.turn = TurnGain(float(sys_.g), None if tg == "estimate"
                             else 1.0 if tg == "identify" else float(tg))
        rd = s.response_delay_s
        self.response_delay = 0.0 if isinstance(rd, str) else float(rd)
        gl = s.gust_lag_s
        self.gust_lag = 0.0 if isinstance(gl, str) else float(gl)
        self.lead = self.response_delay + self.gust_lag
        self._g = float(sys_.g)
        self._x_lead = np.empty(3)
        self._u_prev = np.array([limits.u_min[0], 0.0])
        self._u_plan = self._u_prev.copy()
        self._t_prev: float | None = None
        self.wind_estimate = np.zeros(WIND_DIM)
        self.last_solution: MPCSolution | None = None
        self.last_reference: tuple[np.ndarray, np.ndarray] | None = None
        self.info = StepInfo(tau=trajectory.t0, horizon=self.N)
        self.record: dict[str, Any] = {}

    # --- parts ----------------------------------------------------------------------------
    @property
    def mpc(self) -> LinearMPC:
        """The QP of the nominal horizon."""
        return self.horizons[self.N].mpc

    @property
    def alpha(self) -> float:
        """Speed factor applied at the last step (1 unless an α mode)."""
        return self.strategy.alpha

    @property
    def u_prev(self) -> np.ndarray:
        """The last command ``(v_a, Φ)``."""
        return self._u_prev

    def horizon(self, n: int) -> Horizon:
        """The :class:`Horizon` of ``n`` stages (set up on first use)."""
        hz = self.horizons.get(n)
        if hz is None:
            hz = self.horizons[n] = Horizon(self.problem, self.models, n)
            if self.turn.k != 1.0:
                self._bank_limits(hz)
        return hz

    def _bank_limits(self, hz: Horizon) -> None:
        """The QP's bank box and rate for the applied turn gain (:class:`TurnGain`)."""
        bank, rate = self.turn.plan_limits(self.limits.bank, self.limits.bank_rate)
        hz.mpc.set_input_limits(*self.problem.input_limits(hz.n, bank, rate))

    # --- Controller interface ------------------------------------------------------------
    def reset(self, t0: float, y0: np.ndarray, u0: np.ndarray) -> None:
        """Start a run at ``t0`` from measurement ``y0`` with applied input ``u0``."""
        y0 = np.asarray(y0, float)
        self._u_prev = np.clip(np.asarray(u0, float)[:2], self.limits.u_min, self.limits.u_max)
        self._estimator.reset(y0, self._known_wind)
        self.turn.reset(y0)
        for hz in self.horizons.values():
            hz.reset()
            self._bank_limits(hz)
        self.strategy.reset()
        tau = self.clock.reset(float(t0), y0)
        self._t_prev = float(t0)
        self.last_solution = None
        self.info = StepInfo(tau=tau, tau_c=self.clock.tau_c, horizon=self.N)

    def carry_wind(self, estimate: np.ndarray) -> None:
        """Continue from a wind estimate (a controller taking over mid-flight, e.g. at a
        replanning switch): call after :meth:`reset`; without it the first step would fly
        the no-wind reference until the estimator has differenced two measurements."""
        if self._known_wind is None:
            self._estimator.continue_from(estimate)

    def _wind(self, t: float, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                      np.ndarray, float]:
        """``(w, w_ref, w_mod, gust, dt)``: the mean wind estimate (or the known wind), the
        winds of the reference and of the prediction model (zero where the settings leave
        them out), the gust (current minus mean wind; zero for a known wind or without the
        model's wind) and the time since the previous step; the models follow ``w_ref``."""
        s = self.settings
        dt = t - self._t_prev if self._t_prev is not None else 0.0
        self._t_prev = t
        if self._known_wind is not None:
            w = self._known_wind
            gust = self._zero_w
        else:
            est = self._estimator
            w = est.update(y, dt)
            gust = est.current - w if s.wind_model else self._zero_w
        self.wind_estimate = w
        w_ref = w if s.wind_reference else self._zero_w
        w_mod = w if s.wind_model else self._zero_w
        self.models.update(w_ref)
        return w, w_ref, w_mod, gust, dt

    def _lead(self, x: np.ndarray, y: np.ndarray, w: np.ndarray, gust: np.ndarray) -> np.ndarray:
        """The state :attr:`lead` ahead of ``x``: the measured airspeed and bank
        (``y[4]``, ``y[5]``) held, turning at the applied gain's ``k g tan Φ / v_a``, in the
        current wind ``w + gust`` (closed form of the constant turn)."""
        d = self.lead
        va = float(y[4])
        psi = float(x[2])
        r = self.turn.k * self._g * math.tan(float(y[5])) / va
        out = self._x_lead
        if abs(r * d) > 1e-9:
            p1 = psi + r * d
            out[0] = x[0] + va / r * (math.sin(p1) - math.sin(psi))
            out[1] = x[1] - va / r * (math.cos(p1) - math.cos(psi))
            out[2] = p1
        else:
            out[0] = x[0] + va * d * math.cos(psi)
            out[1] = x[1] + va * d * math.sin(psi)
            out[2] = psi
        out[0] += d * (float(w[0]) + float(gust[0]))
        out[1] += d * (float(w[1]) + float(gust[1]))
        return out

    def step(self, t: float, y: np.ndarray) -> np.ndarray:
        """Command ``(v_a, Φ)`` for the measurement ``y = (x, y, Ψ, h, v_a, Φ)`` at ``t``."""
        t_start = time.perf_counter()
        w, w_ref, w_mod, gust, dt = self._wind(t, y)
        turn = self.turn
        if turn.update(y, dt):
            for h in self.horizons.values():
                self._bank_limits(h)
        up = self._u_plan
        up[0] = self._u_prev[0]
        up[1] = turn.to_plan(float(self._u_prev[1]))
        clock = self.clock
        strategy = self.strategy
        tau = clock.advance(t, y, dt, strategy.alpha)
        hz = self.horizon(strategy.next_horizon())
        x = clock.shown_state(y)
        tau_plan = tau
        if self.lead > 0.0:
            x = self._lead(x, y, w, gust)
            tau_plan = tau + self.lead * strategy.lead_alpha * self.models.rate(tau)
        w_mod = hz.model_wind(w_mod, gust)
        sol, x_ref, u_ref, alpha = strategy.plan(hz, x, up, tau_plan, w_ref, w_mod)
        strategy.alpha = alpha
        u = sol.u[0, :2].copy()
        if turn.k != 1.0:              # the QP's bank → the command (within the real limits)
            lim = self.limits
            step = lim.bank_rate * self.Te
            prev = float(self._u_prev[1])
            phi = min(max(turn.to_command(float(u[1])), prev - step, -lim.bank), prev + step, lim.bank)
            u[1] = phi
        self._u_prev = u
        self.last_solution = sol
        self.last_reference = (x_ref, u_ref)
        rec = {"wind_estimate": w, "x_ref_used": x_ref[0], "u_ref_used": u_ref[0],
               "turn_gain": turn.k}
        rec.update(clock.record())
        self.record = rec
        self.info = StepInfo(tau=tau, tau_c=clock.tau_c, alpha=alpha, cell=int(hz.cells[0]),  # type: ignore[index]
                             solve_s=time.perf_counter() - t_start, status=sol.status,
                             horizon=hz.n)
        return u
