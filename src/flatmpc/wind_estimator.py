"""One steady-wind estimator for every controller (the MPC modes, L1 guidance, the fault guard).

The controllers do not know the wind; they estimate it from the measurements as the
difference of the ground velocity (consecutive positions) and the air velocity
(airspeed along the heading).
"""

from __future__ import annotations

import math

import numpy as np

from .errors import ScenarioError
from .linearize import WIND_DIM

__all__ = ["WindEstimator"]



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
        Filter time constant [s], > 0. Each user sets its own: the MPC modes
        ``controller.wind_filter_s`` (30 s, long against gusts), L1 ``wind_tau`` (2 s), the
        measurement guard 3 s.
    """

    #: Shortest time between two measurements that is differenced [s].
    MIN_DT = 1e-6

    def __init__(self, time_constant: float) -> None:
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

