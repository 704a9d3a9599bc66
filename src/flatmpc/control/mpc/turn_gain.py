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

__all__ = ["TurnGain"]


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
