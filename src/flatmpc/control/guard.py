"""A guard that keeps bad measurements away from a controller.

:class:`MeasurementGuard` wraps a :class:`~flatmpc.control.base.Controller`: a measurement
that is non-finite or out of range is rejected and replaced by a dead-reckoned
prediction from the last good one, so a NaN never reaches the wrapped controller (and
its QP). The step is then marked :attr:`~flatmpc.control.base.SolverStatus.BAD_MEASUREMENT`.
The faults themselves are simulated by :class:`~flatmpc.sim.sensors.SensorFaults`.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from flatmpc.control.base import Controller, SolverStatus, StepInfo
from flatmpc.control.mpc.discretize import discretize
from flatmpc.control.wind_estimator import WindEstimator
from flatmpc.errors import ScenarioError, SimulationError
from flatmpc.models.uav3dof import UAV3DOF
from flatmpc.settings.limits import Limits

__all__ = ["MeasurementGuard"]

_N_Y = 6   # (x, y, Ψ, h, v_a, Φ)


def _forwarded(name: str, doc: str) -> property:
    """A read-only property returning the wrapped controller's attribute ``name``."""
    return property(lambda self: getattr(self._inner, name), doc=doc)


class MeasurementGuard(Controller):
    """Reject non-finite or out-of-range measurements before they reach ``controller``.

    A measurement is rejected when any entry is non-finite, the airspeed is outside
    ``[0.3 v_min, 2 v_max]``, ``|Φ| > 1.5`` rad, or the position moved more than
    ``max_jump_m + 2 v_max Δt`` from the last accepted (or predicted) one. It is then
    replaced by a prediction: the 3-DOF model's own step (8.35) (RK4, at most 0.1 s per
    step) over ``Δt`` from the last estimate under the last command, with the wind of a
    :class:`~flatmpc.control.wind_estimator.WindEstimator` over the accepted measurements. ``info.status`` of that step is
    :attr:`SolverStatus.BAD_MEASUREMENT`.

    Parameters
    ----------
    controller : Controller
        The wrapped controller. ``info`` and ``record`` are forwarded (``record`` with
        an extra ``measurement_rejected`` flag), and so are its declared capabilities
        (``wind_estimate``, ``carry_wind``, ``replans`` and, for a replanning controller,
        ``references``, ``trajectory``, ``reference_index``, ``time_offset``, ``switches``).
    limits : Limits
        Airspeed limits used by the range checks.
    max_jump_m : float
        Allowed position jump beyond what the vehicle can fly in ``Δt`` [m], > 0.

    Attributes
    ----------
    rejected : int
        Measurements rejected since :meth:`reset`.
    """

    #: Time constant of the guard's wind estimate [s].
    WIND_FILTER_S = 3.0
    #: Longest step of the dead reckoning [s].
    PREDICT_STEP_S = 0.1

    def __init__(self, controller: Controller, limits: Limits, *, max_jump_m: float = 200.0) -> None:
        if not isinstance(controller, Controller):
            raise ScenarioError(f"controller: expected a Controller, got {type(controller).__name__}")
        if not isinstance(limits, Limits):
            raise ScenarioError(f"limits: expected a Limits, got {type(limits).__name__}")
        if (isinstance(max_jump_m, bool) or not isinstance(max_jump_m, (int, float))
                or not math.isfinite(max_jump_m) or max_jump_m <= 0):
            raise ScenarioError(f"max_jump_m: expected a finite distance > 0 m, got {max_jump_m!r}")
        self._inner = controller
        self.limits = limits
        self.max_jump_m = float(max_jump_m)
        self.name = f"{controller.name}+guard"
        self.rejected = 0
        self._bad = False
        self._info = StepInfo()
        self._y: np.ndarray | None = None
        self._t = 0.0
        self._u = np.zeros(2)
        self._wind = WindEstimator(self.WIND_FILTER_S)
        self._t_ok = 0.0             # time of the last accepted measurement [s]
        self._model = UAV3DOF()

    # --- the wrapped controller's declared capabilities ---------------------------------
    @property  # type: ignore[override]
    def replans(self) -> bool:
        """Whether the wrapped controller switches references."""
        return self._inner.replans

    @property  # type: ignore[override]
    def wind_estimate(self) -> np.ndarray | None:
        """The wrapped controller's wind estimate."""
        return self._inner.wind_estimate

    def carry_wind(self, estimate: np.ndarray) -> None:
        self._inner.carry_wind(estimate)

    # a replanning controller's own interface (``replans`` only)
    references = _forwarded("references", "The replanning controller's references.")
    trajectory = _forwarded("trajectory", "The replanning controller's current reference.")
    reference_index = _forwarded("reference_index", "Index of the reference flown at the last step.")
    time_offset = _forwarded("time_offset", "Absolute time of the current reference's start [s].")
    switches = _forwarded("switches", "The replanning controller's switches.")
    identified_on = _forwarded("identified_on", "The vehicle the wrapped controller was identified on.")

    @property
    def controller(self) -> Controller:
        """The wrapped controller."""
        return self._inner

    @property  # type: ignore[override]
    def info(self) -> StepInfo:
        """The wrapped controller's step info; status ``BAD_MEASUREMENT`` on a rejected step."""
        return self._info if self._bad else self._inner.info

    @property
    def record(self) -> dict[str, Any]:
        """The wrapped controller's per-step record plus ``measurement_rejected`` (0/1) and
        ``y_used`` (6,), the measurement passed on (the prediction on a rejected step)."""
        r = dict(self._inner.record)
        r["measurement_rejected"] = float(self._bad)
        r["y_used"] = self._y.copy() if self._y is not None else np.full(_N_Y, np.nan)
        return r

    def _problem(self, y: np.ndarray, dt: float | None) -> str:
        """Why ``y`` is rejected ('' when accepted)."""
        if y.shape != (_N_Y,):
            return f"shape {y.shape}"
        if not np.all(np.isfinite(y)):
            return "non-finite entry"
        lim = self.limits
        if not 0.3 * lim.airspeed_min <= y[4] <= 2.0 * lim.airspeed_max:
            return f"airspeed {y[4]:.1f} m/s"
        if abs(y[5]) > 1.5:
            return f"bank {y[5]:.2f} rad"
        if dt is not None and self._y is not None:
            jump = math.hypot(y[0] - self._y[0], y[1] - self._y[1])
            if jump > self.max_jump_m + 2.0 * lim.airspeed_max * dt:
                return f"position jump {jump:.0f} m"
        return ""

    def _predict(self, dt: float) -> np.ndarray:
        """Dead reckoning of the last estimate over ``dt`` under the last command: the
        model's own RK4 step, at most :data:`PREDICT_STEP_S` at a time."""
        y = np.array(self._y, float, copy=True)
        u = np.array([max(float(self._u[0]), 1e-3), float(self._u[1])])
        w = self._wind.estimate
        n = max(1, math.ceil(dt / self.PREDICT_STEP_S))
        x = y[:3]
        for _ in range(n):
            x = discretize(self._model, x, u, dt / n, "rk4", w)
        y[:3] = x
        y[4], y[5] = u
        return y

    def reset(self, t0: float, y0: np.ndarray, u0: np.ndarray) -> None:
        y0 = np.asarray(y0, float)
        self._y = None
        why = self._problem(y0, None)
        if why:
            raise SimulationError(f"initial measurement: rejected ({why}), got {y0.tolist()}")
        self._y = y0.copy()
        self._t = float(t0)
        self._u = np.asarray(u0, float)[:2].copy()
        self._wind.reset(y0)
        self._t_ok = float(t0)
        self.rejected = 0
        self._bad = False
        self._inner.reset(t0, y0, u0)

    def step(self, t: float, y: np.ndarray) -> np.ndarray:
        y = np.asarray(y, float)
        dt = max(float(t) - self._t, 0.0)
        why = self._problem(y, dt)
        if why:
            self.rejected += 1
            y_use = self._predict(dt) if dt > 0 else np.array(self._y, float, copy=True)
        else:
            y_use = y
        if not why:
            self._wind.update(y_use, float(t) - self._t_ok)
            self._t_ok = float(t)
        self._bad = bool(why)
        u = np.asarray(self._inner.step(t, y_use), float)
        if self._bad:
            self._info = replace(self._inner.info, status=SolverStatus.BAD_MEASUREMENT)
        self._y = y_use.copy()
        self._t = float(t)
        self._u = u[:2].copy()
        return u
