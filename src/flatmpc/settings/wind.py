"""Steady wind, given as components or as speed and the direction it blows *from*.

Frames: x north, y east. ``Wind.from_meteo(5, pi/2)`` is 5 m/s from the east, i.e.
blowing toward the west: components ``(d_x, d_y) = (0, -5)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flatmpc.errors import ScenarioError

__all__ = ["Wind", "parse_wind"]


@dataclass(frozen=True)
class Wind:
    """Steady horizontal wind in the NED frame.

    Attributes
    ----------
    dx : float
        North component of the air-mass velocity [m/s].
    dy : float
        East component [m/s].
    """

    dx: float = 0.0
    dy: float = 0.0

    def __post_init__(self) -> None:
        for name in ("dx", "dy"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ScenarioError(f"wind.{name}: expected a finite number in m/s, got {v!r}")

    @classmethod
    def from_meteo(cls, speed: float, from_rad: float) -> "Wind":
        """Wind of ``speed`` [m/s] blowing FROM direction ``from_rad`` (rad, from north toward east)."""
        if not math.isfinite(speed) or speed < 0:
            raise ScenarioError(f"wind speed: expected a finite number >= 0 m/s, got {speed!r}")
        if not math.isfinite(from_rad):
            raise ScenarioError(f"wind direction: expected a finite angle, got {from_rad!r}")
        return cls(-speed * math.cos(from_rad), -speed * math.sin(from_rad))

    @property
    def vector(self) -> np.ndarray:
        """Components ``(d_x, d_y)`` as an array of shape (2,)."""
        return np.array([self.dx, self.dy])

    @property
    def speed(self) -> float:
        """Wind speed [m/s]."""
        return math.hypot(self.dx, self.dy)

    @property
    def from_deg(self) -> float:
        """Direction the wind blows from, degrees in [0, 360) from north toward east."""
        if self.speed == 0.0:
            return 0.0
        return math.degrees(math.atan2(-self.dy, -self.dx)) % 360.0

    def label(self) -> str:
        """Human-readable description, e.g. ``"5.0 m/s from 090°"``."""
        if self.speed == 0.0:
            return "no wind"
        return f"{self.speed:.1f} m/s from {self.from_deg:03.0f}°"


def parse_wind(text: str) -> Wind:
    """Parse a CLI wind spec: ``"dx,dy"`` (m/s north, east) or ``"SPEED@FROM_DEG"``.

    Raises
    ------
    ScenarioError
        If the text is neither form or holds a non-finite number.
    """
    s = text.strip()
    try:
        if "@" in s:
            sp, dg = s.split("@", 1)
            return Wind.from_meteo(float(sp), math.radians(float(dg)))
        parts = s.split(",")
        if len(parts) != 2:
            raise ValueError
        return Wind(float(parts[0]), float(parts[1]))
    except ScenarioError:
        raise
    except ValueError:
        raise ScenarioError(
            f"--wind: expected 'dx,dy' (m/s north,east) or 'SPEED@FROM_DEG' such as '5@90', got {text!r}"
        ) from None
