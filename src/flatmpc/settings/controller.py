"""Controller settings: the ``[controller]`` table of a scenario, shared by every mode."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flatmpc.errors import ScenarioError
from flatmpc.validate import integer, number, vector

__all__ = ["AUTO_DT", "AUTO_FIRST_DT", "AUTO_FIRST_STEPS", "ControllerSettings"]


#: ``prediction_dt = "auto"``: the first stages' step [s], how many, and the step after [s].
AUTO_FIRST_DT = 0.25
AUTO_FIRST_STEPS = 4
AUTO_DT = 0.5


@dataclass(frozen=True)
class ControllerSettings:
    """MPC settings (the ``[controller]`` table).

    Attributes
    ----------
    Te : float
        Control period [s], > 0.
    horizon : int
        Prediction horizon ``N_p`` (steps), >= 1.
    Q : tuple of 3 floats
        Diagonal state weights on ``(x, y, Ψ)`` (``Q_frame = "world"``), or on the
        along-track error, the cross-track error and ``Ψ`` (``Q_frame = "path"``).
    Q_frame : {"world", "path"}
        Frame of the position weights. ``"world"``: ``Q[0]`` on the north error and
        ``Q[1]`` on the east error. ``"path"``: ``Q[0]`` on the error along the reference
        ground track of the selected Voronoi cell and ``Q[1]`` across it (the stage
        weight ``Rᵀ diag(Q[0], Q[1]) R`` with ``R`` the rotation by the cell's track
        angle, and the Riccati terminal cost of that weight); the weights change only
        with the cell, when OSQP re-factors anyway.
    R : tuple of 2 floats
        Diagonal input weights on ``(v_a, Φ)``.
    rate_weight : tuple of 2 floats
        Weights ``S`` (>= 0) of the input-rate penalty ``Σ S_i (Δu_i)² / Δt`` (the
        integral of ``S u̇²`` for piecewise-constant inputs; ``Δt = Te`` from the applied
        input to the first move, ``dt_pred`` between stages); 0 is the chapter's cost.
    rate_penalty : str
        ``"deviation"``: ``rate_weight`` penalises the moves' departure from the
        reference input's own moves (following the reference costs nothing);
        ``"absolute"``: the moves themselves (the plan then lags a varying reference
        input). See :class:`flatmpc.control.mpc.LinearMPC`.
    prediction_dt : float, tuple of ``horizon`` floats, "auto", or None
        Step(s) of the prediction model [s]: one step for every stage, or one per stage
        (a non-uniform horizon, short steps first); ``None`` means ``Te`` (the chapter's
        choice); ``"auto"`` (default) is :data:`AUTO_FIRST_STEPS` stages of
        :data:`AUTO_FIRST_DT` then stages of :data:`AUTO_DT` — with the default 20 stages
        a 9 s look-ahead, long enough for the bank-rate limit (0.04 rad/s) to be seen,
        with short first stages for a quick reaction to gusts.
    terminal : str
        ``"riccati"`` (terminal cost from the discrete Riccati equation of the local
        linearization) or ``"none"`` (the chapter's literal problem).
    wind_model : bool
        Include the (estimated) wind terms of (8.35) in the prediction model.
    wind_reference : bool
        Wind-aware flat maps: reference heading, airspeed and bank from the air-relative
        velocity ``ż − d`` with the (estimated) wind ``d`` (the chapter: ``ż``).
    timing : str
        ``"wind-feasible"`` (fly the reference's path at a virtual-time rate ``σ <= 1``
        that keeps the wind-aware airspeed within its limits, see
        :class:`flatmpc.control.mpc.WindTiming`) or ``"nominal"`` (``τ = t``, the chapter).
    n_lin : int
        Number of linearization points ``N_l`` along the reference (100: a cell change, which
        makes OSQP re-factor its KKT matrix, about every 1.5 s on the paper path).
    model : str
        ``"single"`` (the chapter: one Voronoi cell over the horizon) or
        ``"time-varying"`` (each stage uses its own reference point's cell).
    discretization : str
        ``"euler"`` (8.7) or ``"rk4"``.
    affine : str
        Affine term of the stage models: ``"cell"`` (the chapter's ``d_j`` (8.14) of the
        Voronoi cell) or ``"reference"`` (expansion about the reference itself: the
        cell's ``A_j, B_j`` with ``d_k`` chosen so that the model reproduces
        ``f^d(x_k^ref, u_k^ref)``, removing the bias ``β_j(x_k^ref, u_k^ref)``).
    reference_input : str
        With ``affine = "reference"``: how the reference input runs over a prediction
        stage in that expansion. ``"linear"``: interpolated linearly between the stage
        times (the QP's deviation ``δu`` is held) — the applied command follows the
        reference input every ``Te``, so the model's residual along a consistent
        reference is ~0. ``"hold"``: ``u_k^ref`` held over the stage, so the residual
        carries the hold's discretisation error (``O(dt² Φ̇)`` in a bank ramp), which
        the QP then corrects though the plant never makes it.
    alpha_bounds : tuple of 2 floats
        Bounds of the speed-profile factor α (path-following modes with α).
    alpha_weight : float
        Weight of ``(α − 1)²`` in the cost.
    adaptive_horizon : bool
        Adapt ``N_p`` per Remark 8.8 in the α modes.
    retime_threshold : float
        Path mode: re-time only when the distance to the reference exceeds this [m]
        (0 re-times every step).
    tracking_retime : float
        Tracking mode: re-initialise the virtual time by the closest point (8.20) whenever
        the vehicle is farther than this from its reference point [m] (the chapter's
        "whenever the real trajectory steers too far away from the reference"); the
        re-timings are counted (``retimings`` in the metrics). ``inf``: never (pure
        time-based tracking, the chapter's (8.18)). Default 2 m: within it the clock runs
        on the nominal time (the clean flights never re-time), and a turbulent flight is
        re-timed before its error grows.
    wind_filter_s : float
        Time constant of the wind estimator's mean-wind filter [s]
        (:class:`flatmpc.control.mpc.WindEstimator`): long against the correlation time of
        turbulence (Dryden ``L/V`` ≈ 8 s at 150 m), so that gusts do not drive the
        wind-aware reference; the estimate still starts as the running mean of the raw
        estimates, exact from the first step under a steady wind.
    gust_filter_s : "auto" or float
        Time constant of the estimator's *current* wind (mean plus gust) [s], > 0: short,
        so that the prediction model sees the drift the vehicle has now. ``"auto"``
        (default): the steady-state Kalman filter of the position with the wind as a
        random walk driven by Dryden light turbulence at the reference's altitude and
        airspeed, against the scenario's position noise (``simulation.noise_std``),
        designed when the controller is made (:func:`flatmpc.make_controller`, by
        :func:`~flatmpc.control.identify.design_gust_time_constant`): 0.05 s without noise,
        0.098 s with 5 cm; a controller class built directly takes 0.05 s.
    gust_decay_s : float
        The prediction model's wind at stage ``k`` (starting ``t_k`` after now) is
        ``w_mean + (w_current − w_mean) e^{−t_k / gust_decay_s}``: the gust measured now,
        decaying over the horizon. 0: the model uses the mean wind only. Default 20 s,
        longer than Dryden's correlation time (``L/V`` ≈ 8 s at 150 m): the observer's gust
        also carries the vehicle's own departure from the model (its sideslip), which
        persists.
    turn_gain : "identify", "estimate" or float
        The vehicle's turn-rate gain ``k`` in ``Ψ̇ = k g tan Φ / v_a``
        (:mod:`flatmpc.control.mpc.turn_gain`); the QP's bank is mapped to the command
        ``atan(tan Φ_p / k)`` so that the vehicle turns as predicted. ``"identify"``:
        identified on the plant in calm air when the controller is made
        (:func:`flatmpc.make_controller`, :func:`~flatmpc.control.identify.identify_turn_gain`:
        0.943 for the 6-DOF Aerosonde under its autopilot, 1 for the 3-DOF plant; a
        controller class built directly takes 1, with a warning); ``"estimate"``: least
        squares in flight (biased low, to 0.8–0.87, in moderate turbulence); a number fixes
        it; 1 is the chapter's coordinated turn (no map).
    response_delay_s : "identify" or float
        Delay of the vehicle's turn behind the bank command [s], compensated: the QP
        plans from the state predicted this far ahead (the measured airspeed and bank and
        the current wind held) against the reference as far ahead, so that its first
        command is the one the vehicle's turn will answer. ``"identify"`` (default):
        identified on the plant in calm air when the controller is made
        (:func:`~flatmpc.control.identify.identify_response_delay`: 0.2 s for the 6-DOF
        Aerosonde under its autopilot, 0 for the 3-DOF plant; a controller class built
        directly takes 0, with a warning); a number ≥ 0 fixes it; 0 is the chapter's
        instantaneous model.
    gust_lag_s : "identify" or float
        Lag of the vehicle's drift behind a side gust [s], added to the lead of
        ``response_delay_s``: the QP plans from the state ``response_delay_s +
        gust_lag_s`` ahead. A real airframe weathercocks into a side gust, so the wind the
        model's drift ``ṗ = v_a (cos Ψ, sin Ψ) + w`` sees in its motion answers a gust late,
        and the MPC with it. ``"identify"`` (default): identified on the
        plant in calm air when the controller is made
        (:func:`~flatmpc.control.identify.identify_gust_lag`, a side-wind step: 0.3 s for
        the 6-DOF Aerosonde, 0 for the 3-DOF plant; a controller class built directly
        takes 0, with a warning);
        a number ≥ 0 fixes it. It trades calm-air precision for precision in turbulence
        (the measured trade is on the Robust flight results page).
    wind_tol : float
        The linearization tables and the wind-feasible timing are rebuilt along the
        wind-aware reference when the mean wind estimate moved more than this from theirs
        [m/s] (a rebuild costs a few milliseconds; the reference itself always flies the current
        estimate).
    osqp_check_termination : int
        OSQP tests for termination every this many iterations, >= 1 (the exported C
        controller uses the same). Every 10 (default): in turbulence, where a step's QP
        takes tens of iterations, a test every iteration costs more than it saves; where
        the QP converges in a few iterations (calm air), 1 is the fastest;
        ``benchmarks/bench_codegen.py --check-termination N`` measures both.
    qp_solver : {"daqp", "osqp"}
        The QP's solver, for every mode and the C export. ``"daqp"`` (default): DAQP's
        dual active-set method on the QP condensed to the inputs
        (:mod:`flatmpc.control.mpc.condensed`), exact at termination and warm-started
        from the last working set; its condensation is redone when the model or the
        terminal weight changes (a new Voronoi cell). ``"osqp"``: OSQP's ADMM on the
        sparse QP, to its tolerances (``osqp_*``), warm-started; its work grows linearly
        with the horizon, where the condensed QP's set-up grows with its cube, so it
        suits long horizons and ``model = "time-varying"`` (a new model every step).
    osqp_max_iter : int
        OSQP's iteration limit per QP, >= 1 (the exported C controller uses the same); it
        bounds the step's worst case. At the limit the last iterate is applied
        (:class:`~flatmpc.control.base.SolverStatus` ``MAX_ITER``, counted). Default 150;
        a lower limit shortens the step's tail for a less exact plan in turbulence.
    """

    Te: float = 0.01
    horizon: int = 20
    Q: tuple[float, ...] = (10.0, 300.0, 0.1)
    Q_frame: str = "path"
    R: tuple[float, ...] = (1.0e6, 1.0e5)
    rate_weight: tuple[float, ...] = (3.0e5, 3.0e4)
    rate_penalty: str = "deviation"
    prediction_dt: float | tuple[float, ...] | str | None = "auto"
    terminal: str = "riccati"
    wind_model: bool = True
    wind_reference: bool = True
    timing: str = "wind-feasible"
    n_lin: int = 100
    model: str = "single"
    discretization: str = "rk4"
    affine: str = "reference"
    reference_input: str = "linear"
    alpha_bounds: tuple[float, float] = (0.5, 1.5)
    alpha_weight: float = 1.0
    adaptive_horizon: bool = False
    retime_threshold: float = 0.0
    tracking_retime: float = 2.0
    wind_filter_s: float = 30.0
    gust_filter_s: str | float = "auto"
    gust_decay_s: float = 20.0
    turn_gain: str | float = "identify"
    response_delay_s: str | float = "identify"
    gust_lag_s: str | float = "identify"
    wind_tol: float = 0.5
    osqp_check_termination: int = 10
    osqp_max_iter: int = 150
    qp_solver: str = "daqp"

    def __post_init__(self) -> None:
        number("controller.Te", self.Te, lo=0.0, lo_open=True)
        integer("controller.horizon", self.horizon, lo=1)
        q = vector("controller.Q", self.Q, 3)
        r = vector("controller.R", self.R, 2)
        if np.any(q < 0):
            raise ScenarioError(f"controller.Q: expected weights >= 0, got {q.tolist()}")
        if np.any(r <= 0):
            raise ScenarioError(f"controller.R: expected weights > 0 (R must be positive definite), got {r.tolist()}")
        rw = vector("controller.rate_weight", self.rate_weight, 2)
        if np.any(rw < 0):
            raise ScenarioError(f"controller.rate_weight: expected weights >= 0, got {rw.tolist()}")
        object.__setattr__(self, "rate_weight", tuple(float(v) for v in rw))
        object.__setattr__(self, "Q", tuple(float(v) for v in q))
        object.__setattr__(self, "R", tuple(float(v) for v in r))
        if isinstance(self.prediction_dt, (list, tuple, np.ndarray)):
            pd = vector("controller.prediction_dt", self.prediction_dt, self.horizon)
            if np.any(pd <= 0):
                raise ScenarioError(f"controller.prediction_dt: expected steps > 0 s, got {pd.tolist()}")
            object.__setattr__(self, "prediction_dt", tuple(float(v) for v in pd))
        elif isinstance(self.prediction_dt, str):
            if self.prediction_dt != "auto":
                raise ScenarioError(f"controller.prediction_dt: expected a step in s, {self.horizon} "
                                    f"steps or 'auto', got {self.prediction_dt!r}")
        elif self.prediction_dt is not None:
            number("controller.prediction_dt", self.prediction_dt, lo=0.0, lo_open=True)
        if self.Q_frame not in ("world", "path"):
            raise ScenarioError(f"controller.Q_frame: expected 'world' or 'path', got {self.Q_frame!r}")
        if self.terminal not in ("riccati", "none"):
            raise ScenarioError(f"controller.terminal: expected 'riccati' or 'none', got {self.terminal!r}")
        if not isinstance(self.wind_model, bool):
            raise ScenarioError(f"controller.wind_model: expected true or false, got {self.wind_model!r}")
        if not isinstance(self.wind_reference, bool):
            raise ScenarioError(f"controller.wind_reference: expected true or false, got {self.wind_reference!r}")
        if self.timing not in ("wind-feasible", "nominal"):
            raise ScenarioError(f"controller.timing: expected 'wind-feasible' or 'nominal', got {self.timing!r}")
        integer("controller.n_lin", self.n_lin, lo=1)
        if self.model not in ("single", "time-varying"):
            raise ScenarioError(f"controller.model: expected 'single' or 'time-varying', got {self.model!r}")
        if self.discretization not in ("euler", "rk4"):
            raise ScenarioError(f"controller.discretization: expected 'euler' or 'rk4', got {self.discretization!r}")
        if self.affine not in ("cell", "reference"):
            raise ScenarioError(f"controller.affine: expected 'cell' or 'reference', got {self.affine!r}")
        if self.rate_penalty not in ("deviation", "absolute"):
            raise ScenarioError(f"controller.rate_penalty: expected 'deviation' or 'absolute', "
                                f"got {self.rate_penalty!r}")
        if self.reference_input not in ("linear", "hold"):
            raise ScenarioError(f"controller.reference_input: expected 'linear' or 'hold', "
                                f"got {self.reference_input!r}")
        ab = vector("controller.alpha_bounds", self.alpha_bounds, 2)
        if not 0 < ab[0] <= ab[1]:
            raise ScenarioError(f"controller.alpha_bounds: expected [lo, hi] with 0 < lo <= hi, got {ab.tolist()}")
        object.__setattr__(self, "alpha_bounds", (float(ab[0]), float(ab[1])))
        number("controller.alpha_weight", self.alpha_weight, lo=0.0)
        if not isinstance(self.adaptive_horizon, bool):
            raise ScenarioError(f"controller.adaptive_horizon: expected true or false, got {self.adaptive_horizon!r}")
        number("controller.retime_threshold", self.retime_threshold, lo=0.0)
        trt = self.tracking_retime
        if isinstance(trt, bool) or not isinstance(trt, (int, float)) or math.isnan(trt) or trt <= 0:
            raise ScenarioError(f"controller.tracking_retime: expected a distance > 0 m (inf for "
                                f"never), got {trt!r}")
        object.__setattr__(self, "tracking_retime", float(trt))
        number("controller.wind_filter_s", self.wind_filter_s, lo=0.0, lo_open=True)
        if self.gust_filter_s != "auto":
            if isinstance(self.gust_filter_s, str):
                raise ScenarioError(f"controller.gust_filter_s: expected 'auto' or a time "
                                    f"constant > 0 s, got {self.gust_filter_s!r}")
            number("controller.gust_filter_s", self.gust_filter_s, lo=0.0, lo_open=True)
            object.__setattr__(self, "gust_filter_s", float(self.gust_filter_s))
        number("controller.gust_decay_s", self.gust_decay_s, lo=0.0)
        number("controller.wind_tol", self.wind_tol, lo=0.0)
        integer("controller.osqp_check_termination", self.osqp_check_termination, lo=1)
        integer("controller.osqp_max_iter", self.osqp_max_iter, lo=1)
        if self.qp_solver not in ("daqp", "osqp"):
            raise ScenarioError(f"controller.qp_solver: expected 'daqp' or 'osqp', got "
                                f"{self.qp_solver!r}")
        tg = self.turn_gain
        if tg not in ("identify", "estimate"):
            if isinstance(tg, bool) or not isinstance(tg, (int, float)) or not 0.5 <= tg <= 2.0:
                raise ScenarioError(f"controller.turn_gain: expected 'identify', 'estimate' or a "
                                    f"number in [0.5, 2], got {tg!r}")
            object.__setattr__(self, "turn_gain", float(tg))
        for key, noun in (("response_delay_s", "delay"), ("gust_lag_s", "lag")):
            v = getattr(self, key)
            if v != "identify":
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v <= 2.0:
                    raise ScenarioError(f"controller.{key}: expected 'identify' or a {noun} in "
                                        f"[0, 2] s, got {v!r}")
                object.__setattr__(self, key, float(v))

    @property
    def dt_pred(self) -> float:
        """Prediction step of the first stage [s]."""
        return self.stage_dts[0]

    @property
    def stage_dts(self) -> tuple[float, ...]:
        """Prediction step of every stage [s], ``horizon`` values."""
        if isinstance(self.prediction_dt, tuple):
            return self.prediction_dt
        if self.prediction_dt == "auto":
            k = min(AUTO_FIRST_STEPS, self.horizon)
            return (AUTO_FIRST_DT,) * k + (AUTO_DT,) * (self.horizon - k)
        dt = self.Te if self.prediction_dt is None else float(self.prediction_dt)
        return (dt,) * self.horizon
