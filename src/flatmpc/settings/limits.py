"""Input and input-rate limits of the UAV (the chapter's Section 8.5 values by default)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from flatmpc.errors import ScenarioError
from flatmpc.validate import number

__all__ = ["Limits"]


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
    climb_rate : float
        Largest climb rate ``dh/dt`` of the reference [m/s], > 0.
    sink_rate : float
        Largest sink rate ``−dh/dt`` of the reference [m/s], > 0.
    vertical_accel : float
        Largest ``|d²h/dt²|`` of the reference [m/s²], > 0.

    Notes
    -----
    The vertical limits only matter for missions whose waypoints change altitude. Their
    defaults are set for the Aerosonde-class airframe of the 6-DOF plant (Beard & McLain,
    *Small Unmanned Aircraft*, Princeton University Press, 2012, App. E parameters), from
    what that model holds under its autopilot (``benchmarks/bench_climb.py``): at 18 m/s it
    climbs steadily at 6 m/s with 0.88 throttle and sinks at 2 m/s with 0.27 throttle, while
    3 m/s of sink at idle already overspeeds it. The climb limit (4 m/s) keeps a throttle
    reserve for turns; the sink limit (2 m/s) is the idle-power bound. For comparison,
    ArduPlane's TECS defaults are ``TECS_CLMB_MAX`` 5 m/s, ``TECS_SINK_MAX`` 5 m/s and
    ``TECS_VERT_ACC`` 7 m/s² (a correction bound, not a reference's); the reference's
    vertical acceleration is kept at 1 m/s² (0.1 g) for a smooth pitch demand.
    """

    airspeed_min: float = 18.0
    airspeed_max: float = 25.0
    bank: float = 0.43
    airspeed_rate: float = 0.2
    bank_rate: float = 0.04
    climb_rate: float = 4.0
    sink_rate: float = 2.0
    vertical_accel: float = 1.0

    def __post_init__(self) -> None:
        for f in ("airspeed_min", "airspeed_max", "bank", "airspeed_rate", "bank_rate",
                  "climb_rate", "sink_rate", "vertical_accel"):
            object.__setattr__(self, f, number(f"limits.{f}", getattr(self, f)))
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
        for f, unit in (("climb_rate", "m/s"), ("sink_rate", "m/s"), ("vertical_accel", "m/s^2")):
            if getattr(self, f) <= 0:
                raise ScenarioError(f"limits.{f}: expected > 0 {unit}, got {getattr(self, f)}")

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
