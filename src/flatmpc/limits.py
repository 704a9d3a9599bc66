"""Input and input-rate limits of the UAV (the chapter's Section 8.5 values by default)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import ScenarioError

__all__ = ["Limits"]


def _finite(name: str, v: object) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ScenarioError(f"{name}: expected a finite number, got {v!r}")
    return float(v)


@dataclass(frozen=True)
class Limits:
    """Box and rate limits on the pseudo-controls ``(v_a, Φ)``.

    Attributes
    ----------
    airspeed_min, airspeed_max : float
        Airspeed range [m/s], ``0 < min <= max``.
    bank : float
        Largest bank magnitude [rad], in ``(0, π/2)``.
    airspeed_rate : float
        Largest ``|dv_a/dt|`` [m/s²], > 0.
    bank_rate : float
        Largest ``|dΦ/dt|`` [rad/s], > 0.
    """

    airspeed_min: float = 18.0
    airspeed_max: float = 25.0
    bank: float = 0.43
    airspeed_rate: float = 0.2
    bank_rate: float = 0.04

    def __post_init__(self) -> None:
        for f in ("airspeed_min", "airspeed_max", "bank", "airspeed_rate", "bank_rate"):
            object.__setattr__(self, f, _finite(f"limits.{f}", getattr(self, f)))
        if self.airspeed_min <= 0:
            raise ScenarioError(f"limits.airspeed: minimum must be > 0 m/s, got {self.airspeed_min}")
        if self.airspeed_min > self.airspeed_max:
            raise ScenarioError(
                f"limits.airspeed: expected [min, max] with min <= max, got "
                f"[{self.airspeed_min}, {self.airspeed_max}]")
        if not 0 < self.bank < math.pi / 2:
            raise ScenarioError(f"limits.bank: expected a value in (0, pi/2) rad, got {self.bank}")
        if self.airspeed_rate <= 0:
            raise ScenarioError(f"limits.airspeed_rate: expected > 0 m/s^2, got {self.airspeed_rate}")
        if self.bank_rate <= 0:
            raise ScenarioError(f"limits.bank_rate: expected > 0 rad/s, got {self.bank_rate}")

    @property
    def u_min(self) -> tuple[float, float]:
        """Lower input bounds ``(v_a, Φ)``."""
        return (self.airspeed_min, -self.bank)

    @property
    def u_max(self) -> tuple[float, float]:
        """Upper input bounds ``(v_a, Φ)``."""
        return (self.airspeed_max, self.bank)

    @property
    def du_max(self) -> tuple[float, float]:
        """Rate bounds ``(dv_a/dt, dΦ/dt)`` (per second)."""
        return (self.airspeed_rate, self.bank_rate)
