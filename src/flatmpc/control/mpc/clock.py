"""How the virtual time τ of the reference advances: the clocks of the MPC modes.

:class:`NominalClock`
    Time-based tracking (8.18): ``τ = t``, or with the wind-feasible timing the same
    path flown at ``dτ/dt = σ(τ)`` (:class:`~flatmpc.control.mpc.reference.WindTiming`).
:class:`RetimedClock`
    The path modes, and tracking with a finite ``controller.tracking_retime``: the
    closest-point re-timing (8.20)–(8.21) under a
    :class:`~flatmpc.control.closest_point.RetimingPolicy` (every step, or only past a distance),
    τ advancing by (8.34), ``α σ Te``, in between; and the capture of a vehicle far from
    the path (see :meth:`RetimedClock.shown_state`).

Far from the path (the chapter's start at (−30, −800, 150), Fig. 8.9)
    * The first search of (8.20) is global: the vehicle joins the path at its closest
      point (the waypoints before it are not flown, as (8.20) reads).
    * τ may advance at most ``PathSettings.max_advance · T_e`` per step (the look-ahead
      window of the forward search is that long): where the closest point slides fast
      along the path (a vehicle far away, near a centre of curvature), τ cannot race
      ahead and skip waypoints; near the path the closest point moves at most
      ``(V + W)/V_ref ≈ 1.5`` times the nominal rate, far below the bound, so the bound
      never binds there, and the window is far shorter than the time between two passes
      of a self-crossing path.
    * The MPC is a linearization about the reference, valid for errors of metres, not
      hundreds of metres: at a distance ``d`` from the closest point larger than
      ``e(d) = clip(capture_gain · d^(2/3), capture_distance, capture_max)``, the
      measured position is moved toward the path so that the QP sees an offset of
      exactly ``e(d)`` (its Voronoi cell is chosen there too). The MPC's own feedback
      then flies a steady intercept at the angle it uses for that offset (roughly
      proportional to it: about 16° at 30 m), and sees the true error once within
      ``capture_distance``. Why this schedule: the lateral speed ``v sin θ`` of the
      intercept must be cancelled before the path at a lateral jerk of at most
      ``g · bank_rate`` (the bank-rate limit), which allows a closing speed growing like
      ``(d² g Φ̇_max)^(1/3)``; so the offset shown grows like ``d^(2/3)``, from 30 m near
      the path (a fixed 45 m already overshoots by ~10 m, a fixed 60 m falls into a
      rate-limited limit cycle) to at most 60 m far away (about 30°, where the heading
      linearization is still fair).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from flatmpc.control.closest_point import ClosestPoint, Retimer, RetimingPolicy
from flatmpc.planning.trajectory import Trajectory
from flatmpc.control.mpc.horizon import Models

__all__ = ["Clock", "NominalClock", "RetimedClock"]


class Clock(ABC):
    """The virtual time of a controller's reference.

    Attributes
    ----------
    tau : float
        Virtual time of the current step [s].
    tau_c : float
        Closest-point time (8.20) when the step re-timed, ``nan`` otherwise.
    """

    tau: float = 0.0
    tau_c: float = math.nan

    @abstractmethod
    def reset(self, t0: float, y0: np.ndarray) -> float:
        """Start a run at ``t0`` from the measurement ``y0``; returns τ."""

    @abstractmethod
    def advance(self, t: float, y: np.ndarray, dt: float, alpha: float) -> float:
        """τ of the step at ``t`` with measurement ``y``, ``dt`` after the previous step,
        whose speed factor was ``alpha``; returns τ."""

    def shown_state(self, y: np.ndarray) -> np.ndarray:
        """The state the QP sees (the measured state by default)."""
        return y[:3]

    def record(self) -> dict[str, Any]:
        """Per-step values for ``SimResult.extras`` (none by default)."""
        return {}


class NominalClock(Clock):
    """``τ = t``, or ``dτ/dt = σ(τ)`` with the models' wind-feasible timing (tracking (8.18))."""

    def __init__(self, models: Models) -> None:
        self.models = models

    def reset(self, t0: float, y0: np.ndarray) -> float:
        self.tau = float(t0)
        self.tau_c = math.nan
        return self.tau

    def advance(self, t: float, y: np.ndarray, dt: float, alpha: float) -> float:
        timing = self.models.timing
        if timing is None:
            self.tau = float(t)
        elif dt > 0.0:
            self.tau = float(timing.advance(self.tau, dt))
        return self.tau


class RetimedClock(Clock):
    """Closest-point re-timing (8.20) under a policy, (8.34) in between, and the capture.

    Parameters
    ----------
    trajectory : Trajectory
    models : Models
        For the wind-feasible rate σ of the advance.
    Te : float
        Control period [s].
    path : PathSettings
        Search window (``max_advance``), capture schedule and table step.
    threshold : float
        Re-time only past this distance from the reference point [m] (0: every step).

    Attributes
    ----------
    closest : ClosestPoint
    retimer : Retimer
    """

    def __init__(self, trajectory: Trajectory, models: Models, Te: float, path: Any,
                 threshold: float) -> None:
        window = path.max_advance * Te
        self.models = models
        self.path = path
        self.closest = ClosestPoint(trajectory, window_s=window, table_dt=min(path.table_dt, window))
        self.retimer = Retimer(self.closest, Te, RetimingPolicy(threshold))
        self.threshold = float(threshold)
        self._x = np.empty(3)

    def reset(self, t0: float, y0: np.ndarray) -> float:
        self.tau = self.retimer.reset(np.asarray(y0, float)[:2])
        self.tau_c = self.tau
        return self.tau

    def advance(self, t: float, y: np.ndarray, dt: float, alpha: float) -> float:
        if dt > 0.0:
            # the advance α σ Te only matters when the policy may skip the re-timing
            rate = alpha * self.models.rate(self.tau) if self.threshold > 0.0 else alpha
            self.tau = self.retimer.step(y[:2], rate)
            self.tau_c = self.retimer.tau_c
        return self.tau

    @property
    def distance(self) -> float:
        """Distance from the vehicle to the reference point at τ [m]."""
        return self.retimer.distance

    def capture_offset(self, distance: float) -> float:
        """Position error shown to the QP at ``distance`` from the closest point [m]."""
        p = self.path
        if not distance > p.capture_distance:
            return float(distance)
        return min(max(p.capture_gain * distance ** (2.0 / 3.0), p.capture_distance),
                   p.capture_max)

    def shown_state(self, y: np.ndarray) -> np.ndarray:
        """The measurement, moved toward the path when farther than ``capture_distance``."""
        xv = self._x
        xv[:] = y[:3]
        d = self.retimer.distance
        if d > self.path.capture_distance:
            cap = self.capture_offset(d)
            z = self.closest.point(self.tau)
            k = 1.0 - cap / d
            xv[0] -= k * (xv[0] - z[0])
            xv[1] -= k * (xv[1] - z[1])
        return xv

    def record(self) -> dict[str, Any]:
        return {"path_distance_m": self.retimer.distance}
