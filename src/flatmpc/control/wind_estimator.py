"""One steady-wind estimator for every controller (the MPC modes, L1 guidance, the fault guard).

The controllers do not know the wind; they estimate it from the measurements as the
difference of the ground velocity (consecutive positions) and the air velocity
(airspeed along the heading).
"""

from __future__ import annotations

import math

import numpy as np

from flatmpc.errors import ScenarioError
from flatmpc.control.mpc.discretize import WIND_DIM

__all__ = ["MIN_GUST_TIME_CONSTANT", "WindEstimator", "kalman_gust_time_constant"]

#: Shortest time constant of the current wind [s]: the observer's gust also takes in the
#: vehicle's own departures from the model (sideslip, the roll response), which a
#: shorter time constant follows no better.
MIN_GUST_TIME_CONSTANT = 0.05


def kalman_gust_time_constant(position_noise_m: float, Te: float, sigma: float,
                              scale_length: float, airspeed: float) -> float:
    """Time constant ``1/ω`` [s] of the current-wind observer as the steady-state Kalman
    filter of the position with the wind as a random walk.

    For ``ṗ = v_air + w``, ``ẇ`` white of intensity ``q`` and the position measured every
    ``Te`` with noise of standard deviation ``σ_p`` (intensity ``r = σ_p² Te``), the
    steady-state (Kalman–Bucy) filter is :class:`WindEstimator`'s α-β observer with
    ``ω = (q/r)^(1/4)`` and damping ``1/√2``. ``q = 2 σ² V / L`` is the white-noise
    intensity that drives first-order Dryden turbulence of intensity ``σ`` and scale
    ``L`` flown at ``V``. Without position noise the result is
    :data:`MIN_GUST_TIME_CONSTANT`, and it is never below it.

    Parameters
    ----------
    position_noise_m : float
        Standard deviation of the measured horizontal position [m], >= 0.
    Te : float
        Measurement period [s], > 0.
    sigma, scale_length : float
        Design turbulence: gust intensity [m/s] and scale length [m], > 0.
    airspeed : float
        Airspeed the turbulence is flown at [m/s], > 0.

    Examples
    --------
    >>> round(kalman_gust_time_constant(0.05, 0.01, 2.12, 200.0, 24.0), 3)
    0.069
    >>> kalman_gust_time_constant(0.0, 0.01, 2.12, 200.0, 24.0)
    0.05
    """
    if not math.isfinite(position_noise_m) or position_noise_m < 0.0:
        raise ScenarioError(f"position_noise_m: expected a finite number >= 0, "
                            f"got {position_noise_m!r}")
    for name, v in (("Te", Te), ("sigma", sigma), ("scale_length", scale_length),
                    ("airspeed", airspeed)):
        if not math.isfinite(v) or v <= 0.0:
            raise ScenarioError(f"{name}: expected a finite number > 0, got {v!r}")
    q = 2.0 * sigma * sigma * airspeed / scale_length
    r = position_noise_m * position_noise_m * Te
    return max(MIN_GUST_TIME_CONSTANT, (r / q) ** 0.25)



class WindEstimator:
    """Wind estimate from consecutive measurements (ground minus air velocity): the mean
    wind and, optionally, the current wind (mean plus turbulence).

    With ``p`` the horizontal position, ``ψ`` the heading and ``v_a`` the airspeed of two
    measurements ``Te`` apart, the raw estimate is::

        ŵ_raw = (p_k − p_{k−1}) / Te − v̄_a (cos ψ̄, sin ψ̄),   ψ̄, v̄_a: means of the two

    (exact to ``O((ψ̇ Te)²)`` for the 3-DOF plant under a zero-order hold), filtered by a
    first-order low pass of time constant ``time_constant``. Without an initial
    estimate the filter starts as the running mean of the raw estimates (gain
    ``max(dt/τ, 1/n)`` at the n-th): exact from the first one on a noise-free plant, and
    not stuck for seconds at one noisy difference (0.05 m of position noise over
    ``Te = 0.01`` s is ~7 m/s in one raw estimate).

    With ``gust_time_constant`` ``τ_g`` a second, fast estimate gives the *current* wind
    (mean plus gust), :attr:`current`; the difference is the gust, separated from the
    mean by its time scale (Dryden turbulence at 150 m and 25 m/s has a correlation time
    ``L/V`` of about 8 s: the mean's filter is long against it, the gust's short). A low
    pass of the raw differences that fast would pass the position noise, amplified by
    ``1/Te``; the current wind is instead the velocity state of a second-order position
    observer (an α-β filter) of bandwidth ``ω = 1/τ_g``, damping 0.7::

        p̂⁻ = p̂ + Te (v̄_a (cos ψ̄, sin ψ̄) + ŵ_c),   e = p − p̂⁻
        p̂ = p̂⁻ + 1.4 ω Te e,   ŵ_c ← ŵ_c + ω² Te e

    (0.05 m of position noise at ``Te = 0.01`` s: 0.1 m/s of noise on ``ŵ_c`` at
    ``τ_g = 0.1`` s, against 0.5 m/s for the low pass of the differences).

    Parameters
    ----------
    time_constant : float
        Time constant of the mean wind [s], > 0. Each user sets its own: the MPC modes
        ``controller.wind_filter_s`` (30 s, long against gusts), L1 ``wind_tau`` (2 s), the
        measurement guard 3 s.
    gust_time_constant : float, optional
        Time constant of the current wind [s], > 0 (the MPC modes'
        ``controller.gust_filter_s``); default: no separate current wind
        (:attr:`current` is the mean).

    Attributes
    ----------
    estimate : ndarray (2,)
        The mean wind [m/s].
    current : ndarray (2,)
        The current wind [m/s].
    """

    #: Shortest time between two measurements that is differenced [s].
    MIN_DT = 1e-6
    #: Largest ``ω Te`` of the α-β observer: the discrete filter is stable for gains
    #: ``α < 2``, ``β < 4 − 2α``; at 0.7 they are 0.98 and 0.49, so measurements far apart
    #: against the time constant (a 0.05 s filter stepped every 0.25 s) cannot make it
    #: diverge. At ``Te = 0.01`` s it binds only below 0.0143 s.
    MAX_OMEGA_DT = 0.7

    def __init__(self, time_constant: float, gust_time_constant: float | None = None) -> None:
        for name, v in (("time_constant", time_constant), ("gust_time_constant", gust_time_constant)):
            if v is not None and (not np.isfinite(v) or v <= 0):
                raise ScenarioError(f"{name}: expected a finite number > 0 s, got {v!r}")
        self.time_constant = float(time_constant)
        self.gust_time_constant = None if gust_time_constant is None else float(gust_time_constant)
        self._p: list[float] | None = None      # the observer's position
        self.estimate = np.zeros(WIND_DIM)
        self.current = self.estimate
        self._y: np.ndarray | None = None
        self._yl: list[float] | None = None
        self._started = False

    def reset(self, y0: np.ndarray, initial: np.ndarray | None = None) -> None:
        """Start from measurement ``y0`` with an initial estimate (default zero)."""
        self._y = np.array(y0, float)
        self._yl = None
        self.estimate = np.zeros(WIND_DIM) if initial is None else np.array(initial, float)
        self.current = self.estimate
        self._started = initial is not None
        self._n = 0
        self._p = None if not np.all(np.isfinite(self._y[:2])) else self._y[:2].tolist()

    def continue_from(self, estimate: np.ndarray) -> None:
        """Take ``estimate`` as the filter's state (the next raw estimates are low-passed
        into it, not averaged from scratch); the measurement history is kept."""
        self.estimate = np.array(estimate, float)
        self.current = self.estimate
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
        vx, vy = va * math.cos(psi), va * math.sin(psi)      # air velocity
        rx = (yl[0] - yp[0]) / dt - vx
        ry = (yl[1] - yp[1]) / dt - vy
        self._yl = yl
        if not (math.isfinite(rx) and math.isfinite(ry)):
            return self.estimate
        if self.gust_time_constant is not None:
            self._observe(yl, vx, vy, dt)
        if not self._started:
            self.estimate = self.current = np.array([rx, ry])
            self._p = [yl[0], yl[1]]
            self._started = True
            self._n = 1
            return self.estimate
        a = min(1.0, dt / self.time_constant)
        if self._n:                         # still averaging from the start
            self._n += 1
            if 1.0 / self._n > a:
                a = 1.0 / self._n
            else:
                self._n = 0
        e = self.estimate
        self.estimate = np.array([e[0] + a * (rx - e[0]), e[1] + a * (ry - e[1])])
        if self.gust_time_constant is None:
            self.current = self.estimate
        return self.estimate

    def _observe(self, yl: list[float], vx: float, vy: float, dt: float) -> None:
        """One step of the α-β position observer (class notes) for the measured position
        ``yl[:2]`` and the mean air velocity ``(vx, vy)`` of the step."""
        p = self._p
        if p is None:
            self._p = [yl[0], yl[1]]
            return
        w = self.current
        om = min(dt / self.gust_time_constant, self.MAX_OMEGA_DT)      # ω Te
        ka, kb = min(1.0, 1.4 * om), om * om / dt
        px = p[0] + dt * (w[0] + vx)
        py = p[1] + dt * (w[1] + vy)
        ex, ey = yl[0] - px, yl[1] - py
        self._p = [px + ka * ex, py + ka * ey]
        self.current = np.array([w[0] + kb * ex, w[1] + kb * ey])

