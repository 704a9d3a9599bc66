"""The vehicle's turn-rate gain, estimated in flight, and the bank map that makes the
prediction model's coordinated turn true.

The MPC predicts with the coordinated turn of (8.35), ``Ψ̇ = g tan Φ / v_a``. A real
airframe under its autopilot turns at ``Ψ̇ = k g tan Φ / v_a`` with ``k`` near but not at
1 (sideslip, the yaw damper's washout: the 6-DOF Aerosonde here turns at k ≈ 0.94). A
steady gain error is a steady disturbance the MPC only corrects through its position
error, which costs a standing offset in every turn (about 0.4 m of the 6-DOF path error).

:class:`TurnGain` estimates ``k`` from the measurements by least squares with forgetting
(measured heading rate against the measured ``g tan Φ / v_a``, with a prior at 1 that
holds in straight flight), and maps the QP's bank ``Φ_p`` (the bank of the ideal model)
to the command ``Φ = atan(tan Φ_p / k)``, so that the vehicle turns as predicted. The
QP's bank box and rate limit are those of the command in the QP's coordinates
(:meth:`TurnGain.plan_limits`), so every command stays within the real limits.
"""

from __future__ import annotations

import math

import numpy as np

from flatmpc.errors import ScenarioError
from flatmpc.sim.plant import Plant
from flatmpc.settings.wind import Wind

__all__ = ["TurnGain", "identify_gust_lag", "identify_response_delay", "identify_turn_gain"]


class TurnGain:
    """Turn-rate gain ``k`` of ``Ψ̇ = k g tan Φ / v_a``: estimated, or fixed.

    Parameters
    ----------
    g : float
        Gravitational acceleration of the prediction model [m/s²].
    fixed : float, optional
        A fixed gain (1: the chapter's model, no map); default: estimated.
    time_constant : float
        Memory of the least-squares estimate [s].
    prior_rate : float
        Weight of the prior ``k = 1``, as a turn rate [rad/s]: turns slower than this
        barely move the estimate.
    bounds : (float, float)
        The estimate is kept within these.
    tol : float
        The applied gain changes only when the estimate moved more than this from it
        (each change re-writes the QPs' input limits).
    smooth_s : float
        Both turn rates are low-passed with this time constant before the regression [s].

    Attributes
    ----------
    k : float
        The applied gain.
    estimate : float
        The current least-squares estimate.
    """

    def __init__(self, g: float, fixed: float | None = None, *, time_constant: float = 30.0,
                 prior_rate: float = 0.02, bounds: tuple[float, float] = (0.8, 1.25),
                 tol: float = 0.005, smooth_s: float = 2.0) -> None:
        if fixed is not None and not (math.isfinite(fixed) and 0.5 <= fixed <= 2.0):
            raise ScenarioError(f"controller.turn_gain: expected 'estimate' or a number in "
                                f"[0.5, 2], got {fixed!r}")
        self.g = float(g)
        self.fixed = None if fixed is None else float(fixed)
        self.time_constant = float(time_constant)
        self.prior = float(prior_rate) ** 2
        self.bounds = (float(bounds[0]), float(bounds[1]))
        self.tol = float(tol)
        self.smooth_s = float(smooth_s)
        self.reset(None)

    @property
    def estimating(self) -> bool:
        """Whether the gain is estimated in flight."""
        return self.fixed is None

    def reset(self, y0: np.ndarray | None) -> None:
        """Start a run (the estimate back at its prior, or the fixed gain)."""
        self.k = 1.0 if self.fixed is None else self.fixed
        self.estimate = self.k
        self._sxy = 0.0
        self._sxx = 0.0
        self._r = 0.0
        self._x = 0.0
        self._psi: float | None = None if y0 is None else float(y0[2])

    def update(self, y: np.ndarray, dt: float) -> bool:
        """Fold in the measurement ``y`` taken ``dt`` after the previous one; returns
        whether the applied gain :attr:`k` changed."""
        if self.fixed is not None:
            return False
        psi = float(y[2])
        prev, self._psi = self._psi, psi
        va, phi = float(y[4]), float(y[5])
        if prev is None or not dt > 0.0 or not (math.isfinite(psi) and math.isfinite(prev)
                                                and math.isfinite(phi) and va > 0.0):
            return False
        # both rates low-passed first: the bank's fast response to gusts (which the heading
        # follows only after the roll and yaw lags) would bias a regression of the raw ones
        b = min(1.0, dt / self.smooth_s)
        self._r += b * ((psi - prev) / dt - self._r)              # measured heading rate
        self._x += b * (self.g * math.tan(phi) / va - self._x)    # the model's
        r, x = self._r, self._x
        a = min(1.0, dt / self.time_constant)
        self._sxy += a * (x * r - self._sxy)
        self._sxx += a * (x * x - self._sxx)
        est = (self._sxy + self.prior) / (self._sxx + self.prior)
        self.estimate = min(max(est, self.bounds[0]), self.bounds[1])
        if abs(self.estimate - self.k) > self.tol:
            self.k = self.estimate
            return True
        return False

    # --- the bank map ---------------------------------------------------------------------
    def to_command(self, phi_plan: float) -> float:
        """Command ``atan(tan Φ_p / k)`` of the QP's bank ``Φ_p``."""
        if self.k == 1.0:
            return phi_plan
        return math.atan(math.tan(phi_plan) / self.k)

    def to_plan(self, phi: float) -> float:
        """The QP's bank ``atan(k tan Φ)`` of a command ``Φ``."""
        if self.k == 1.0:
            return phi
        return math.atan(self.k * math.tan(phi))

    def plan_limits(self, bank: float, bank_rate: float) -> tuple[float, float]:
        """``(bank, bank_rate)`` of the QP's bank that keep the command within ``bank``
        and ``bank_rate``: ``atan(k tan Φ_max)``, and the rate scaled by the smallest
        ``dΦ_p/dΦ`` on the box (``k cos²Φ_p / cos²Φ``)."""
        k = self.k
        if k == 1.0:
            return bank, bank_rate
        b = math.atan(k * math.tan(bank))
        # dΦ_p/dΦ = k cos²Φ_p / cos²Φ; its smallest value on |Φ| <= bank
        slope = min(k, k * math.cos(b) ** 2 / math.cos(bank) ** 2)
        return b, bank_rate * slope


def identify_turn_gain(plant: Plant, airspeed: float, bank: float = 0.2, Te: float = 0.01,
                       settle_s: float = 10.0, measure_s: float = 10.0, g: float = 9.81) -> float:
    """Turn-rate gain ``k`` of a plant under its inner loops, from two steady turns.

    The plant (give it calm air) is flown at ``airspeed`` with the bank command ``±bank``
    held for ``settle_s + measure_s``; over the last ``measure_s`` the heading change is
    compared with ``∫ g tan Φ / v_a`` of the measured bank and airspeed. Returns the mean
    ratio of the two turns (1 for the 3-DOF plant, whose turn is the model's).
    """
    ratios = []
    n_settle = int(round(settle_s / Te))
    n_meas = int(round(measure_s / Te))
    for sign in (1.0, -1.0):
        plant.reset(np.array([0.0, 0.0, 150.0]), 0.0, airspeed)
        u = np.array([airspeed, sign * bank])
        for _ in range(n_settle):
            plant.step(u, Te)
        model = turned = 0.0
        y = plant.output()
        for _ in range(n_meas):
            plant.step(u, Te)
            y1 = plant.output()
            model += 0.5 * Te * g * (math.tan(y[5]) / y[4] + math.tan(y1[5]) / y1[4])
            turned += math.remainder(y1[2] - y[2], 2.0 * math.pi)
            y = y1
        ratios.append(turned / model)
    k = float(np.mean(ratios))
    if not (math.isfinite(k) and 0.5 <= k <= 2.0):
        raise ScenarioError(f"controller.turn_gain: the plant's identified turn gain {k!r} is "
                            f"outside [0.5, 2]; give a number instead of 'identify'")
    return k


def identify_response_delay(plant: Plant, airspeed: float, k: float = 1.0, Te: float = 0.01,
                            bank: float = 0.3, bank_rate: float = 0.04, max_delay: float = 1.0,
                            g: float = 9.81) -> float:
    """Delay of a plant's turn behind its bank command [s], under its inner loops.

    The plant (give it calm air) is flown at ``airspeed`` through bank reversals at the
    rate limit (0 → ``bank`` → −``bank`` → 0 at ``bank_rate``); the delay is the shift
    ``d`` (a multiple of ``Te`` up to ``max_delay``) that best fits, in least squares,
    the measured heading rate by the model's ``k g tan Φ_c(t − d) / v_a`` of the
    commanded bank. The 6-DOF Aerosonde under its autopilot turns 0.2 s behind its
    command (the roll loop's 0.07 s and the airframe's yaw response); the 3-DOF plant,
    whose turn is the model's, 0.
    """
    ramp = bank / bank_rate
    t = np.arange(0.0, 4.0 * ramp + 20.0, Te)
    phi = (np.clip(bank_rate * (t - 5.0), 0.0, bank)
           - np.clip(bank_rate * (t - 10.0 - ramp), 0.0, 2.0 * bank)
           + np.clip(bank_rate * (t - 15.0 - 3.0 * ramp), 0.0, bank))
    plant.reset(np.array([0.0, 0.0, 150.0]), 0.0, airspeed)
    psi = np.empty(t.size + 1)
    psi[0] = plant.output()[2]
    u = np.array([airspeed, 0.0])
    for i, p in enumerate(phi):
        u[1] = p
        plant.step(u, Te)
        psi[i + 1] = plant.output()[2]
    rate = np.diff(np.unwrap(psi)) / Te            # over each step, under the command phi[i]
    model = k * g * np.tan(phi) / airspeed
    n_max = int(round(max_delay / Te))
    skip = int(round(5.0 / Te))                    # the start, wings level
    errs = [np.mean((rate[skip + s:] - model[skip:model.size - s]) ** 2) for s in range(n_max + 1)]
    best = int(np.argmin(errs))
    if not math.isfinite(errs[best]):
        raise ScenarioError("controller.response_delay_s: the plant's turn could not be "
                            "identified (non-finite heading); give a number instead of 'identify'")
    return best * Te


def identify_gust_lag(plant: Plant, airspeed: float, Te: float = 0.01, gust: float = 1.0,
                      settle_s: float = 1.0, max_lag: float = 2.0) -> float:
    """Lag of a plant's drift behind a side gust [s], under its inner loops.

    The plant (give it calm air; it is left in calm air) is flown straight north at
    ``airspeed``, wings level; after ``settle_s`` the wind steps to ``gust`` m/s toward
    the east (:meth:`~flatmpc.sim.plant.Plant.set_wind`). The wind the prediction model sees
    in the vehicle's motion, ``ṗ − v_a (cos Ψ, sin Ψ)`` over each step (what the wind
    observer differences), is compared with the step: the lag is the time it stays below
    ``1 − e⁻¹`` of it (the time constant of a first-order answer; a multiple of ``Te``,
    at most ``max_lag``). The 6-DOF Aerosonde weathercocks into a side gust: its nose
    takes about 0.3 s to turn into the new relative wind, and until then the vehicle
    neither drifts nor turns as the model of a drift ``ṗ = v_a (cos Ψ, sin Ψ) + w``
    says; the 3-DOF plant, whose drift is the model's, answers within the step (0).
    """
    n_settle = int(round(settle_s / Te))
    n_max = int(round(max_lag / Te))
    plant.set_wind(Wind())
    plant.reset(np.array([0.0, 0.0, 150.0]), 0.0, airspeed)
    u = np.array([airspeed, 0.0])
    for _ in range(n_settle):
        plant.step(u, Te)
    y = plant.output()
    plant.set_wind(Wind(0.0, gust))
    try:
        for i in range(n_max + 1):
            plant.step(u, Te)
            y1 = plant.output()
            seen = (y1[1] - y[1]) / Te - y1[4] * math.sin(y1[2])
            if not math.isfinite(seen):
                break
            if seen >= (1.0 - math.exp(-1.0)) * gust:
                return i * Te
            y = y1
    finally:
        plant.set_wind(Wind())
    raise ScenarioError(f"controller.gust_lag_s: the plant's drift did not answer a side gust "
                        f"within {max_lag} s; give a number instead of 'identify'")
