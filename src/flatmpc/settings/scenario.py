"""Scenarios: TOML files (or built-in names) describing a mission, limits and settings.

A scenario file has the tables ``[mission]``, ``[limits]``, ``[controller]``,
``[planner]`` and ``[simulation]`` (all but ``[mission]`` optional) and an optional
array ``[[events]]``. Unknown keys are errors (a misspelled key must not be silently
ignored). Every error is a :class:`~flatmpc.errors.ScenarioError` whose message names
the file, the key and what was expected.

Built-in scenarios live in ``flatmpc/scenarios/*.toml``; :func:`builtin_names` lists
them and :func:`load_scenario` accepts either a path or a built-in name.

A ground station's mission file (QGroundControl ``.plan``, MAVLink WPL 110
``.waypoints`` / ``.txt``; :mod:`flatmpc.formats.missions`) is a scenario too, with the default
limits and settings; a TOML scenario can fly one with its own limits and settings through
``[mission] file = "survey.plan"`` (relative to the TOML file). The mission then carries
its geodetic origin (the file's home), and so does a TOML mission that gives ``origin =
[lat_deg, lon_deg, alt_m]`` for its local coordinates. What a mission file asks for and
flatmpc does not fly is in :attr:`Scenario.warnings`, never dropped silently.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from flatmpc.errors import ScenarioError
from flatmpc.geo import Origin
from flatmpc.settings.limits import Limits
from flatmpc.settings.wind import Wind

__all__ = [
    "Mission", "ControllerSettings", "PlannerSettings", "SimulationSettings", "Event",
    "MovingTarget", "Scenario", "load_scenario", "parse_scenario", "builtin_names",
]


# --------------------------------------------------------------------------- helpers
def _num(where: str, v: Any, *, lo: float | None = None, hi: float | None = None,
         lo_open: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ScenarioError(f"{where}: expected a finite number, got {v!r}")
    v = float(v)
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise ScenarioError(f"{where}: expected a value {'>' if lo_open else '>='} {lo}, got {v}")
    if hi is not None and v > hi:
        raise ScenarioError(f"{where}: expected a value <= {hi}, got {v}")
    return v


def _int(where: str, v: Any, *, lo: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ScenarioError(f"{where}: expected an integer, got {v!r}")
    if lo is not None and v < lo:
        raise ScenarioError(f"{where}: expected an integer >= {lo}, got {v}")
    return int(v)


def _vec(where: str, v: Any, n: int | tuple[int, ...]) -> np.ndarray:
    ns = (n,) if isinstance(n, int) else n
    if not isinstance(v, (list, tuple, np.ndarray)) or len(v) not in ns:
        exp = " or ".join(str(k) for k in ns)
        raise ScenarioError(f"{where}: expected a list of {exp} numbers, got {v!r}")
    return np.array([_num(f"{where}[{i}]", x) for i, x in enumerate(v)])


def _points(where: str, v: Any) -> np.ndarray:
    """List of 2-D or 3-D points → ``(n, 3)``; a missing altitude is NaN (filled later)."""
    if not isinstance(v, (list, tuple, np.ndarray)):
        raise ScenarioError(f"{where}: expected a list of [north, east] or [north, east, altitude] "
                            f"points, got {v!r}")
    out = np.full((len(v), 3), np.nan)
    for i, p in enumerate(v):
        q = _vec(f"{where}[{i}]", p, (2, 3))
        out[i, : q.size] = q
    return out


def _check_keys(where: str, table: Any, allowed: set[str]) -> Mapping[str, Any]:
    if not isinstance(table, Mapping):
        raise ScenarioError(f"[{where}]: expected a table, got {table!r}")
    for k in table:
        if k not in allowed:
            raise ScenarioError(f"[{where}]: unknown key {k!r}; expected one of {sorted(allowed)}")
    return table


# --------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class Mission:
    """Where the vehicle starts and the waypoints it must pass, in order.

    Attributes
    ----------
    start : ndarray (3,)
        Start ``(north, east, altitude)`` [m].
    waypoints : ndarray (n_wp, 3)
        Waypoints; a 2-D waypoint takes the start's altitude.
    start_heading : float or None
        Heading at the start [rad]; ``None`` lets the planner choose (toward waypoint 1).
    start_airspeed : float or None
        Airspeed at the start [m/s]; ``None`` lets the planner choose.
    """

    start: np.ndarray
    waypoints: np.ndarray
    start_heading: float | None = None
    start_airspeed: float | None = None

    def __post_init__(self) -> None:
        start = np.asarray(self.start, float)
        if start.shape not in ((2,), (3,)) or not np.all(np.isfinite(start)):
            raise ScenarioError(f"mission.start: expected finite [north, east(, altitude)], got {self.start!r}")
        if start.shape == (2,):
            start = np.append(start, 0.0)
        wps = np.asarray(self.waypoints, float)
        if wps.ndim != 2 or wps.shape[1] not in (2, 3):
            raise ScenarioError(f"mission.waypoints: expected a list of [north, east(, altitude)] points, "
                                f"got shape {wps.shape}")
        if wps.shape[0] < 1:
            raise ScenarioError("mission.waypoints: expected at least one waypoint, got an empty list")
        if wps.shape[1] == 2:
            wps = np.column_stack([wps, np.full(len(wps), np.nan)])
        wps = wps.copy()
        wps[np.isnan(wps[:, 2]), 2] = start[2]
        bad = np.argwhere(~np.isfinite(wps))
        if bad.size:
            i, j = bad[0]
            raise ScenarioError(f"mission.waypoints[{i}][{j}]: expected a finite number, got {wps[i, j]}")
        if self.start_heading is not None:
            _num("mission.start_heading", self.start_heading)
        if self.start_airspeed is not None:
            _num("mission.start_airspeed", self.start_airspeed, lo=0.0, lo_open=True)
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "waypoints", wps)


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
        with short first stages for a quick reaction to gusts. See README, "Robust
        flight", for the measured choice.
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
        on the nominal time (the clean flights never re-time); in light turbulence on the
        6-DOF plant 10 m flew 1.4–1.7× the path error of 2 m (README, "Robust flight").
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
        resolved by the runner (:func:`~flatmpc.sim.runner.design_gust_time_constant`): 0.05 s
        without noise, 0.098 s with 5 cm; a controller built directly, without the
        runner, takes 0.05 s.
    gust_decay_s : float
        The prediction model's wind at stage ``k`` (starting ``t_k`` after now) is
        ``w_mean + (w_current − w_mean) e^{−t_k / gust_decay_s}``: the gust measured now,
        decaying over the horizon. 0: the model uses the mean wind only. Default 20 s,
        longer than Dryden's correlation time (``L/V`` ≈ 8 s at 150 m): the observer's gust
        also carries the vehicle's own departure from the model (its sideslip), which
        persists; on the 6-DOF plant in moderate turbulence 20 s flew 2.32 m median where
        6 s flew 2.98 m (README, "Robust flight").
    turn_gain : "identify", "estimate" or float
        The vehicle's turn-rate gain ``k`` in ``Ψ̇ = k g tan Φ / v_a``
        (:mod:`flatmpc.control.mpc.turn_gain`); the QP's bank is mapped to the command
        ``atan(tan Φ_p / k)`` so that the vehicle turns as predicted. ``"identify"``: the
        runner identifies ``k`` on the scenario's plant in calm air before the flight
        (0.943 for the 6-DOF Aerosonde under its autopilot, 1 for the 3-DOF plant; a
        controller built directly, without the runner, takes 1); ``"estimate"``: least
        squares in flight (biased low, to 0.8–0.87, in moderate turbulence); a number fixes
        it; 1 is the chapter's coordinated turn (no map).
    response_delay_s : "identify" or float
        Delay of the vehicle's turn behind the bank command [s], compensated: the QP
        plans from the state predicted this far ahead (the measured airspeed and bank and
        the current wind held) against the reference as far ahead, so that its first
        command is the one the vehicle's turn will answer. ``"identify"`` (default): the
        runner identifies it on the scenario's plant in calm air before the flight
        (:func:`~flatmpc.control.mpc.turn_gain.identify_response_delay`: 0.2 s for the 6-DOF
        Aerosonde under its autopilot, 0 for the 3-DOF plant; a controller built
        directly, without the runner, takes 0); a number ≥ 0 fixes it; 0 is the chapter's
        instantaneous model.
    gust_lag_s : "identify" or float
        Lag of the vehicle's drift behind a side gust [s], added to the lead of
        ``response_delay_s``: the QP plans from the state ``response_delay_s +
        gust_lag_s`` ahead. A real airframe weathercocks into a side gust, so the wind the
        model's drift ``ṗ = v_a (cos Ψ, sin Ψ) + w`` sees in its motion answers a gust late,
        and the MPC with it. ``"identify"`` (default): the runner identifies it on the
        scenario's plant in calm air before the flight
        (:func:`~flatmpc.control.mpc.turn_gain.identify_gust_lag`, a side-wind step: 0.3 s for
        the 6-DOF Aerosonde, 0 for the 3-DOF plant; a controller built directly takes 0);
        a number ≥ 0 fixes it. It trades calm-air precision for turbulence: on the 6-DOF
        plant ``path`` flies 0.16 m rms in calm air where 0 flies 0.064 m, and in moderate
        turbulence 1.88 / 1.86 / 2.32 m median (calm air / 4 / 8 m/s) where 0 flies
        2.29 / 2.25 / 3.20 m (README, "Robust flight").
    wind_tol : float
        The linearization tables and the wind-feasible timing are rebuilt along the
        wind-aware reference when the mean wind estimate moved more than this from theirs
        [m/s] (a rebuild costs ~2.5 ms; the reference itself always flies the current
        estimate).
    osqp_check_termination : int
        OSQP tests for termination every this many iterations, >= 1 (the exported C
        controller uses the same). Every 10 (default): on the 6-DOF plant in turbulence,
        where a step's QP takes tens of iterations, a test every iteration doubles the
        step (C: 62 → 132 µs median, 0.37 → 0.78 ms p99; Python p99 0.55 → 0.9 ms), while
        on the 3-DOF paper case, where it converges in 2–9 iterations, 1 is the fastest
        (C: 14.4 µs against 37.0 µs median, 2026-12-15); ``benchmarks/bench_codegen.py``
        measures both.
    osqp_max_iter : int
        OSQP's iteration limit per QP, >= 1 (the exported C controller uses the same); it
        bounds the step's worst case. At the limit the last iterate is applied
        (:class:`~flatmpc.control.base.SolverStatus` ``MAX_ITER``, counted). Default 150.
        In moderate turbulence on the 6-DOF plant 3.8 % of the steps of the worst flight
        reach 150, and they make the step's p99. Over the 6-DOF campaign 100 brings 85 %
        of the ``path`` flights' step p99 within 1 ms against 69 % (the same machine
        state), for up to 0.07 m more median path error (0.11 m for ``tracking`` and
        ``speed-linear``; ``tracking`` then misses its median target in calm air with
        moderate turbulence); README, "Robust flight", 2026-12-20.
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

    def __post_init__(self) -> None:
        _num("controller.Te", self.Te, lo=0.0, lo_open=True)
        _int("controller.horizon", self.horizon, lo=1)
        q = _vec("controller.Q", self.Q, 3)
        r = _vec("controller.R", self.R, 2)
        if np.any(q < 0):
            raise ScenarioError(f"controller.Q: expected weights >= 0, got {q.tolist()}")
        if np.any(r <= 0):
            raise ScenarioError(f"controller.R: expected weights > 0 (R must be positive definite), got {r.tolist()}")
        rw = _vec("controller.rate_weight", self.rate_weight, 2)
        if np.any(rw < 0):
            raise ScenarioError(f"controller.rate_weight: expected weights >= 0, got {rw.tolist()}")
        object.__setattr__(self, "rate_weight", tuple(float(v) for v in rw))
        object.__setattr__(self, "Q", tuple(float(v) for v in q))
        object.__setattr__(self, "R", tuple(float(v) for v in r))
        if isinstance(self.prediction_dt, (list, tuple, np.ndarray)):
            pd = _vec("controller.prediction_dt", self.prediction_dt, self.horizon)
            if np.any(pd <= 0):
                raise ScenarioError(f"controller.prediction_dt: expected steps > 0 s, got {pd.tolist()}")
            object.__setattr__(self, "prediction_dt", tuple(float(v) for v in pd))
        elif isinstance(self.prediction_dt, str):
            if self.prediction_dt != "auto":
                raise ScenarioError(f"controller.prediction_dt: expected a step in s, {self.horizon} "
                                    f"steps or 'auto', got {self.prediction_dt!r}")
        elif self.prediction_dt is not None:
            _num("controller.prediction_dt", self.prediction_dt, lo=0.0, lo_open=True)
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
        _int("controller.n_lin", self.n_lin, lo=1)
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
        ab = _vec("controller.alpha_bounds", self.alpha_bounds, 2)
        if not 0 < ab[0] <= ab[1]:
            raise ScenarioError(f"controller.alpha_bounds: expected [lo, hi] with 0 < lo <= hi, got {ab.tolist()}")
        object.__setattr__(self, "alpha_bounds", (float(ab[0]), float(ab[1])))
        _num("controller.alpha_weight", self.alpha_weight, lo=0.0)
        if not isinstance(self.adaptive_horizon, bool):
            raise ScenarioError(f"controller.adaptive_horizon: expected true or false, got {self.adaptive_horizon!r}")
        _num("controller.retime_threshold", self.retime_threshold, lo=0.0)
        trt = self.tracking_retime
        if isinstance(trt, bool) or not isinstance(trt, (int, float)) or math.isnan(trt) or trt <= 0:
            raise ScenarioError(f"controller.tracking_retime: expected a distance > 0 m (inf for "
                                f"never), got {trt!r}")
        object.__setattr__(self, "tracking_retime", float(trt))
        _num("controller.wind_filter_s", self.wind_filter_s, lo=0.0, lo_open=True)
        if self.gust_filter_s != "auto":
            if isinstance(self.gust_filter_s, str):
                raise ScenarioError(f"controller.gust_filter_s: expected 'auto' or a time "
                                    f"constant > 0 s, got {self.gust_filter_s!r}")
            _num("controller.gust_filter_s", self.gust_filter_s, lo=0.0, lo_open=True)
            object.__setattr__(self, "gust_filter_s", float(self.gust_filter_s))
        _num("controller.gust_decay_s", self.gust_decay_s, lo=0.0)
        _num("controller.wind_tol", self.wind_tol, lo=0.0)
        _int("controller.osqp_check_termination", self.osqp_check_termination, lo=1)
        _int("controller.osqp_max_iter", self.osqp_max_iter, lo=1)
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


@dataclass(frozen=True)
class PlannerSettings:
    """Trajectory-generation settings (the ``[planner]`` table).

    Attributes
    ----------
    degree : int
        B-spline degree, >= 4 (default 5).
    cruise_speed : float or None
        Nominal speed used for the first time allocation [m/s]; ``None`` = mid-range.
    objective : str
        ``"duration"`` (shortest feasible time allocation) or ``"smoothness"`` (keep the
        cruise speed, minimise jerk only).
    margin : float
        Fraction of every limit kept in reserve while optimising (verification uses the
        full limits), in ``[0, 0.5)``.
    """

    degree: int = 5
    cruise_speed: float | None = None
    objective: str = "duration"
    margin: float = 0.03

    def __post_init__(self) -> None:
        _int("planner.degree", self.degree, lo=4)
        if self.degree > 9:
            raise ScenarioError(f"planner.degree: expected an integer in [4, 9], got {self.degree}")
        if self.cruise_speed is not None:
            _num("planner.cruise_speed", self.cruise_speed, lo=0.0, lo_open=True)
        if self.objective not in ("duration", "smoothness"):
            raise ScenarioError(f"planner.objective: expected 'duration' or 'smoothness', got {self.objective!r}")
        _num("planner.margin", self.margin, lo=0.0, hi=0.49)


@dataclass(frozen=True)
class SimulationSettings:
    """Closed-loop simulation settings (the ``[simulation]`` table).

    Attributes
    ----------
    wind : Wind
        Steady wind (TOML: ``wind = [dx, dy]`` or ``wind_speed`` + ``wind_from_deg``).
    plant : str
        ``"3dof"`` or ``"6dof"``.
    gusts : str
        Dryden preset ``"none"``, ``"light"`` or ``"moderate"`` (6-DOF plant).
    seed : int
        Seed of every random generator of the run.
    margin_s : float
        Time simulated past the end of the reference [s] (under strong wind the
        wind-feasible timing flies the reference up to ~30 % slower than planned).
    path_start : ndarray (3,) or None
        Start of the vehicle in the path-following runs (the chapter's (−30, −800, 150)).
    path_start_heading : float or None
        Heading at ``path_start`` [rad]; ``None``: the path's heading at its closest point.
    noise_std : tuple of 6 floats or None
        Standard deviations of measurement noise on ``(x, y, Ψ, h, v_a, Φ)`` (m, rad, m/s).
    delay_steps : int
        Measurement delay in controller steps.
    nan_rate, outlier_rate : float
        Probability per step of a NaN entry / an out-of-range outlier in the measurement.
    """

    wind: Wind = Wind()
    plant: str = "3dof"
    gusts: str = "none"
    seed: int = 0
    margin_s: float = 120.0
    path_start: np.ndarray | None = None
    path_start_heading: float | None = None
    noise_std: tuple[float, ...] | None = None
    delay_steps: int = 0
    nan_rate: float = 0.0
    outlier_rate: float = 0.0

    def __post_init__(self) -> None:
        if self.noise_std is not None:
            ns = _vec("simulation.noise_std", list(self.noise_std), 6)
            if np.any(ns < 0):
                raise ScenarioError(f"simulation.noise_std: expected values >= 0, got {ns.tolist()}")
            object.__setattr__(self, "noise_std", tuple(float(v) for v in ns))
        _int("simulation.delay_steps", self.delay_steps, lo=0)
        _num("simulation.nan_rate", self.nan_rate, lo=0.0, hi=1.0)
        _num("simulation.outlier_rate", self.outlier_rate, lo=0.0, hi=1.0)
        if self.plant not in ("3dof", "6dof"):
            raise ScenarioError(f"simulation.plant: expected '3dof' or '6dof', got {self.plant!r}")
        if self.gusts not in ("none", "light", "moderate"):
            raise ScenarioError(f"simulation.gusts: expected 'none', 'light' or 'moderate', got {self.gusts!r}")
        _int("simulation.seed", self.seed, lo=0)
        _num("simulation.margin_s", self.margin_s, lo=0.0)
        if self.path_start is not None:
            object.__setattr__(self, "path_start", _vec("simulation.path_start", list(self.path_start), 3))
        if self.path_start_heading is not None:
            _num("simulation.path_start_heading", self.path_start_heading)


@dataclass(frozen=True)
class Event:
    """A timed change of mission (``[[events]]``): at ``at`` seconds the remaining
    waypoints are replaced by ``waypoints``.

    Attributes
    ----------
    at : float
        Time of the event [s], >= 0.
    waypoints : ndarray (n, 3)
        New waypoints (they replace what remains of the mission).
    """

    at: float
    waypoints: np.ndarray

    def __post_init__(self) -> None:
        _num("events.at", self.at, lo=0.0)
        w = np.asarray(self.waypoints, float)
        if w.ndim != 2 or w.shape[0] < 1 or w.shape[1] != 3 or not np.all(np.isfinite(w)):
            raise ScenarioError(f"events.waypoints: expected a non-empty list of finite "
                                f"[north, east, altitude] points, got {self.waypoints!r}")


@dataclass(frozen=True)
class MovingTarget:
    """A waypoint that moves: piecewise-linear positions at given times.

    Attributes
    ----------
    times : ndarray (n,)
        Strictly increasing times [s]; the position is held before the first and after the last.
    positions : ndarray (n, 3)
        Positions ``(north, east, altitude)`` [m].
    replan_period : float
        Time between replanning instants [s], > 0.
    """

    times: np.ndarray
    positions: np.ndarray
    replan_period: float = 10.0

    def __post_init__(self) -> None:
        t = np.asarray(self.times, float)
        p = np.asarray(self.positions, float)
        if t.ndim != 1 or t.size < 1 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ScenarioError(f"moving_target.times: expected strictly increasing finite times, got {self.times!r}")
        if p.shape != (t.size, 3) or not np.all(np.isfinite(p)):
            raise ScenarioError(f"moving_target.positions: expected {t.size} finite [north, east, altitude] "
                                f"points, got shape {p.shape}")
        if not (math.isfinite(self.replan_period) and self.replan_period > 0):
            raise ScenarioError(f"moving_target.replan_period: expected > 0 s, got {self.replan_period!r}")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "positions", p)

    def at(self, t: float) -> np.ndarray:
        """Position (3,) at time ``t``."""
        return np.array([np.interp(t, self.times, self.positions[:, i]) for i in range(3)])


@dataclass(frozen=True)
class Scenario:
    """A complete scenario: mission, limits and settings.

    ``origin`` is the geodetic position of the local frame's origin (a mission file's home,
    or a TOML mission's ``origin``; ``None``: unknown). ``warnings`` are one-line notes on
    what the scenario's mission file asks for and is not flown as written.
    """

    name: str
    mission: Mission
    limits: Limits = field(default_factory=Limits)
    controller: ControllerSettings = field(default_factory=ControllerSettings)
    planner: PlannerSettings = field(default_factory=PlannerSettings)
    simulation: SimulationSettings = field(default_factory=SimulationSettings)
    events: tuple[Event, ...] = ()
    source: str = "<api>"
    moving_target: MovingTarget | None = None
    origin: Origin | None = None
    warnings: tuple[str, ...] = ()

    def with_(self, **changes: Any) -> "Scenario":
        """A copy with some fields replaced (``dataclasses.replace``)."""
        return replace(self, **changes)


# --------------------------------------------------------------------------- parsing
_MISSION_KEYS = {"start", "start_heading", "start_airspeed", "waypoints", "file", "origin"}
_LIMIT_KEYS = {"airspeed", "bank", "airspeed_rate", "bank_rate", "climb_rate", "sink_rate",
               "vertical_accel"}
_SIM_KEYS = {"wind", "wind_speed", "wind_from_deg", "plant", "gusts", "seed", "margin_s",
             "path_start", "path_start_heading", "noise_std", "delay_steps", "nan_rate",
             "outlier_rate"}
_TOP_KEYS = {"name", "mission", "limits", "controller", "planner", "simulation", "events",
             "moving_target"}


def _dataclass_from(cls: type, where: str, table: Mapping[str, Any]) -> Any:
    names = {f.name for f in fields(cls)}
    _check_keys(where, table, names)
    kwargs = {k: (tuple(v) if isinstance(v, list) else v) for k, v in table.items()}
    return cls(**kwargs)


def _file_mission(m: Mapping[str, Any], base_dir: Path | None) -> tuple[Mission, Any]:
    """The mission of ``[mission] file = ...`` and its :class:`~flatmpc.formats.missions.MissionFile`."""
    from flatmpc.formats.missions import read_mission_file

    for k in ("start", "waypoints"):
        if k in m:
            raise ScenarioError(f"mission.{k}: give either 'file' or 'start' and 'waypoints', not both")
    f = m["file"]
    if not isinstance(f, str) or not f:
        raise ScenarioError(f"mission.file: expected the path of a mission file, got {f!r}")
    given = Origin.from_sequence(m["origin"], "mission.origin") if "origin" in m else None
    path = Path(f) if base_dir is None or Path(f).is_absolute() else base_dir / f
    try:
        mf = read_mission_file(path, given)
    except ScenarioError as e:
        raise ScenarioError(f"mission.file: {e}") from None
    return Mission(mf.start, mf.waypoints, m.get("start_heading"), m.get("start_airspeed")), mf


def _file_cruise_speed(mf: Any, limits: Limits) -> tuple[float | None, str | None]:
    """A mission file's commanded speed within ``limits.airspeed``, and a note if clipped."""
    v = mf.cruise_speed
    if v is None:
        return None, None
    c = min(max(v, limits.airspeed_min), limits.airspeed_max)
    if c == v:
        return v, None
    return c, (f"commanded speed {v:g} m/s outside limits.airspeed [{limits.airspeed_min:g}, "
               f"{limits.airspeed_max:g}]: cruise speed {c:g} m/s")


def parse_scenario(data: Mapping[str, Any], name: str = "scenario", source: str = "<api>",
                   base_dir: str | Path | None = None) -> Scenario:
    """Build a :class:`Scenario` from a parsed TOML mapping (errors name ``source``).

    ``base_dir`` is where a relative ``[mission] file`` is looked for (default: the
    working directory); :func:`load_scenario` passes the TOML file's directory.
    """
    try:
        _check_keys("top level", data, _TOP_KEYS)
        if "mission" not in data:
            raise ScenarioError("[mission]: missing table (needs 'start' and 'waypoints', or 'file')")
        m = _check_keys("mission", data["mission"], _MISSION_KEYS)
        mfile = None
        origin = None
        if "file" in m:
            mission, mfile = _file_mission(m, None if base_dir is None else Path(base_dir))
            origin = mfile.origin
        else:
            for k in ("start", "waypoints"):
                if k not in m:
                    raise ScenarioError(f"mission.{k}: missing key")
            start = _vec("mission.start", m["start"], (2, 3))
            wps = _points("mission.waypoints", m["waypoints"])
            mission = Mission(start, wps, m.get("start_heading"), m.get("start_airspeed"))
            if "origin" in m:
                origin = Origin.from_sequence(m["origin"], "mission.origin")

        lt = _check_keys("limits", data.get("limits", {}), _LIMIT_KEYS)
        lk: dict[str, float] = {}
        if "airspeed" in lt:
            a = _vec("limits.airspeed", lt["airspeed"], 2)
            lk["airspeed_min"], lk["airspeed_max"] = float(a[0]), float(a[1])
        for k in ("bank", "airspeed_rate", "bank_rate", "climb_rate", "sink_rate", "vertical_accel"):
            if k in lt:
                lk[k] = _num(f"limits.{k}", lt[k])
        limits = Limits(**lk)

        controller = _dataclass_from(ControllerSettings, "controller", data.get("controller", {}))
        planner = _dataclass_from(PlannerSettings, "planner", data.get("planner", {}))
        warnings: tuple[str, ...] = ()
        if mfile is not None:
            # the file's commanded speed, unless the scenario gives planner.cruise_speed
            speed, note = _file_cruise_speed(mfile, limits)
            if speed is not None and "cruise_speed" not in data.get("planner", {}):
                planner = replace(planner, cruise_speed=speed)
            notes = list(mfile.notes) + ([note] if note and planner.cruise_speed == speed else [])
            if notes:
                warnings = (f"{Path(mfile.source).name}: {'; '.join(notes)}",)

        st = dict(_check_keys("simulation", data.get("simulation", {}), _SIM_KEYS))
        wind = Wind()
        if "wind" in st and ("wind_speed" in st or "wind_from_deg" in st):
            raise ScenarioError("simulation.wind: give either 'wind' = [dx, dy] or 'wind_speed' and "
                                "'wind_from_deg', not both")
        if "wind" in st:
            w = _vec("simulation.wind", st.pop("wind"), 2)
            wind = Wind(float(w[0]), float(w[1]))
        elif "wind_speed" in st or "wind_from_deg" in st:
            sp = _num("simulation.wind_speed", st.pop("wind_speed", 0.0), lo=0.0)
            fr = _num("simulation.wind_from_deg", st.pop("wind_from_deg", 0.0))
            wind = Wind.from_meteo(sp, math.radians(fr))
        if "path_start" in st:
            st["path_start"] = _vec("simulation.path_start", st["path_start"], 3)
        sim = SimulationSettings(wind=wind, **st)
        if wind.speed >= limits.airspeed_min:
            raise ScenarioError(
                f"simulation.wind: speed {wind.speed:.2f} m/s must be below the minimum airspeed "
                f"{limits.airspeed_min} m/s, or the vehicle cannot make headway")

        evs = data.get("events", [])
        if not isinstance(evs, list):
            raise ScenarioError(f"[[events]]: expected an array of tables, got {evs!r}")
        events = []
        for i, ev in enumerate(evs):
            e = _check_keys(f"events[{i}]", ev, {"at", "waypoints"})
            if "at" not in e or "waypoints" not in e:
                raise ScenarioError(f"events[{i}]: expected keys 'at' and 'waypoints'")
            w = _points(f"events[{i}].waypoints", e["waypoints"])
            w[np.isnan(w[:, 2]), 2] = mission.start[2]
            events.append(Event(_num(f"events[{i}].at", e["at"], lo=0.0), w))
        target = None
        if "moving_target" in data:
            mtab = _check_keys("moving_target", data["moving_target"], {"times", "positions", "replan_period"})
            for k in ("times", "positions"):
                if k not in mtab:
                    raise ScenarioError(f"moving_target.{k}: missing key")
            if not isinstance(mtab["times"], list):
                raise ScenarioError(f"moving_target.times: expected a list of times, got {mtab['times']!r}")
            times = np.array([_num(f"moving_target.times[{i}]", v) for i, v in enumerate(mtab["times"])])
            pos = _points("moving_target.positions", mtab["positions"])
            pos[np.isnan(pos[:, 2]), 2] = mission.start[2]
            target = MovingTarget(times, pos, _num("moving_target.replan_period",
                                                   mtab.get("replan_period", 10.0), lo=0.0, lo_open=True))
        nm = data.get("name", name)
        if not isinstance(nm, str):
            raise ScenarioError(f"name: expected a string, got {nm!r}")
        return Scenario(nm, mission, limits, controller, planner, sim,
                        tuple(sorted(events, key=lambda e: e.at)), source, target, origin, warnings)
    except ScenarioError as e:
        raise ScenarioError(f"{source}: {e}") from None
    except TypeError as e:  # wrong value types reaching a dataclass
        raise ScenarioError(f"{source}: {e}") from None


def builtin_names() -> list[str]:
    """Names of the built-in scenarios (``paper``, ``paper-literal``, ...)."""
    root = resources.files("flatmpc") / "scenarios"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def load_scenario(spec: str | Path) -> Scenario:
    """Load a scenario from a TOML path, a mission file or a built-in name.

    A path ending in ``.plan``, ``.waypoints`` or ``.txt`` is a mission file
    (:mod:`flatmpc.formats.missions`) flown with the default limits and settings (its
    DO_CHANGE_SPEED as the planner's cruise speed); its name is the file's stem.

    Raises
    ------
    ScenarioError
        If the file cannot be read or parsed, or a key is missing, misspelled or invalid.
    """
    from flatmpc.formats.missions import MISSION_SUFFIXES

    spec_s = str(spec)
    path = Path(spec_s)
    if path.suffix.lower() in MISSION_SUFFIXES:
        return _from_mission_file(path, spec_s)
    if not spec_s.endswith(".toml") and not path.is_file():
        # a built-in name is the built-in even where a directory of that name (e.g. an
        # output directory "paper/") sits in the working directory
        if path.is_dir() and spec_s not in builtin_names():
            raise ScenarioError(f"scenario {spec_s!r}: is a directory, not a scenario file")
        if spec_s in builtin_names():
            text = (resources.files("flatmpc") / "scenarios" / f"{spec_s}.toml").read_text()
            src = f"built-in scenario '{spec_s}'"
            return parse_scenario(_loads(text, src), spec_s, src)
        raise ScenarioError(f"scenario {spec_s!r}: no such file, and not a built-in scenario "
                            f"(built-ins: {', '.join(builtin_names())})")
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ScenarioError(f"{spec_s}: cannot read the scenario file ({e.strerror})") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"{spec_s}: not a UTF-8 text file") from None
    return parse_scenario(_loads(text, spec_s), path.stem, spec_s, path.parent)


def _from_mission_file(path: Path, spec: str) -> Scenario:
    from flatmpc.formats.missions import read_mission_file

    mf = read_mission_file(path)
    limits = Limits()
    speed, note = _file_cruise_speed(mf, limits)
    notes = list(mf.notes) + ([note] if note else [])
    warnings = (f"{path.name}: {'; '.join(notes)}",) if notes else ()
    return Scenario(path.stem, Mission(mf.start, mf.waypoints), limits,
                    planner=PlannerSettings(cruise_speed=speed), source=spec, origin=mf.origin,
                    warnings=warnings)


def _loads(text: str, src: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{src}: not valid TOML ({e})") from None
